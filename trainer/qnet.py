"""The shared Q-network (PAPER.md, MADQN): an MLP obs_dim -> hidden... -> n_actions with ReLU.

The network is an ``nn.Sequential`` stored as ``self.layers``, so the state_dict keys are stable:
``layers.0.weight``, ``layers.0.bias``, ``layers.2.weight``, ... (odd indices are the ReLUs).
:func:`save_policy` writes exactly those float32 tensors to ``policy.safetensors``; the numpy
runtime in :mod:`agent.qnetwork` reads them without torch.  A ``policy.residual`` network adds the buffer
``residual_scale`` (core.observation.RESIDUAL_KEY) and the heuristic prior to its output, or (with the buffer
``residual_choice``) to the values its moves are chosen by (:meth:`QNetwork.choice`).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import torch
from torch import nn

from core.actions import N_MOVES
from core.observation import GUIDED_SCORES, OBS_DIMS, PAPER_DIM, RESIDUAL_CHOICE_KEY, RESIDUAL_KEY

OBS_DIM = PAPER_DIM  # the 54-dim state of core.observation.rl_features
N_ACTIONS = N_MOVES

# Written into every policy file; bump when the file layout (key names, activation) changes.
POLICY_FORMAT = "emberswarm-qnet"
POLICY_VERSION = "1"


class QNetwork(nn.Module):
    """MLP ``obs_dim -> hidden[0] -> ... -> hidden[-1] -> n_actions``, ReLU between layers.

    With ``residual_scale`` > 0 (policy.residual) the output is the MLP's plus core.observation.residual_prior
    of the guided input (the same formula in torch), and the last layer starts at zero: the untrained network
    ranks moves as the heuristic does.  With ``residual_in = "choice"`` the output is the MLP's alone and the
    prior is added by :meth:`choice`, where a move is chosen.
    """

    def __init__(self, obs_dim: int, n_actions: int, hidden: list[int] | tuple[int, ...],
                 residual_scale: float = 0.0, residual_in: str = "q"):
        super().__init__()
        self.obs_dim = int(obs_dim)
        self.n_actions = int(n_actions)
        self.hidden = [int(h) for h in hidden]
        widths = [self.obs_dim, *self.hidden, self.n_actions]
        mods: list[nn.Module] = []
        for i in range(len(widths) - 1):
            mods.append(nn.Linear(widths[i], widths[i + 1]))
            if i < len(widths) - 2:
                mods.append(nn.ReLU())
        self.layers = nn.Sequential(*mods)
        self.residual = residual_scale > 0
        self.residual_in = residual_in
        if residual_in not in ("q", "choice"):
            raise ValueError(f"residual_in = {residual_in!r} is not 'q' or 'choice'")
        if self.residual:
            if (self.obs_dim, self.n_actions) != (OBS_DIMS["guided"], N_MOVES):
                raise ValueError(f"policy.residual needs the guided input ({OBS_DIMS['guided']}) and {N_MOVES} "
                                 f"moves, not {self.obs_dim} inputs and {self.n_actions} outputs")
            self.register_buffer(RESIDUAL_KEY, torch.tensor([float(residual_scale)], dtype=torch.float32))
            if residual_in == "choice":
                self.register_buffer(RESIDUAL_CHOICE_KEY, torch.ones(1, dtype=torch.float32))
            nn.init.zeros_(self.layers[-1].weight)  # after the default init, so the RNG draws are unchanged
            nn.init.zeros_(self.layers[-1].bias)

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        q = self.layers(obs)
        return q + self._prior(obs) if self.residual and self.residual_in == "q" else q

    def choice(self, obs: torch.Tensor, q: torch.Tensor) -> torch.Tensor:
        """What a move is chosen by, from this network's ``q = self(obs)``: q itself, or q + the prior when the
        prior stays outside Q (residual_in = choice)."""
        return q + self._prior(obs) if self.residual and self.residual_in == "choice" else q

    def _prior(self, obs: torch.Tensor) -> torch.Tensor:
        s = obs[:, GUIDED_SCORES]
        return getattr(self, RESIDUAL_KEY) * (s - s.max(dim=1, keepdim=True).values)


def policy_arrays(net: QNetwork) -> dict[str, np.ndarray]:
    """The network's weights as contiguous float32 numpy arrays, keyed like its state_dict.

    This is what :func:`save_policy` writes and what ``agent.qnetwork.NumpyQNetwork.from_arrays``
    accepts (e.g. weights pushed to drone processes over the wire).
    """
    return {k: np.ascontiguousarray(v.detach().to("cpu", torch.float32).numpy())
            for k, v in net.state_dict().items()}


def policy_metadata(net: QNetwork, metadata: dict | None = None) -> dict[str, str]:
    """The string metadata of a policy file: the architecture plus the caller's entries."""
    meta = {str(k): v if isinstance(v, str) else json.dumps(v) for k, v in (metadata or {}).items()}
    meta |= {
        "format": POLICY_FORMAT,
        "version": POLICY_VERSION,
        "obs_dim": str(net.obs_dim),
        "n_actions": str(net.n_actions),
        "hidden": json.dumps(net.hidden),
        **({"residual_scale": str(float(getattr(net, RESIDUAL_KEY))), "residual_in": net.residual_in}
           if net.residual else {}),
        "activation": "relu",
    }
    return meta


def save_policy(net: QNetwork, path: str | Path, metadata: dict | None = None) -> Path:
    """Write the weights (float32 only) and string metadata to ``path`` (a ``policy.safetensors`` file).

    Non-string metadata values are JSON-encoded; the architecture keys (``obs_dim``, ``n_actions``,
    ``hidden``, ``format``, ``version``, ``activation``) always come from ``net`` and win over the
    caller's entries of the same name.  The write goes to a temporary file first, so a reader never
    sees half a file.
    """
    from safetensors.numpy import save_file

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    save_file(policy_arrays(net), str(tmp), metadata=policy_metadata(net, metadata))
    tmp.replace(path)
    return path
