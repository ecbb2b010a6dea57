"""The Q-network at execution time, in numpy only (no torch anywhere in agent/).

Reads the ``policy.safetensors`` written by ``trainer.qnet.save_policy`` (keys ``layers.{i}.weight`` /
``layers.{i}.bias`` of an MLP with ReLU between layers, weight shape ``(out, in)`` as in torch) or the
same arrays received over the wire (:meth:`NumpyQNetwork.from_arrays`).  All math is float32.  A file with
a ``residual_scale`` tensor is a ``policy.residual`` network: core.observation.residual_prior is added to the
MLP's output (Q), or, with a ``residual_choice`` tensor too, only where a move is chosen (:meth:`greedy`).
This module sets no thread counts: the process that imports it decides (e.g. OMP_NUM_THREADS).
"""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np

from core.observation import OBS_DIMS, RESIDUAL_CHOICE_KEY, RESIDUAL_KEY, residual_prior

_KEY = re.compile(r"^layers\.(\d+)\.(weight|bias)$")


class NumpyQNetwork:
    """A float32 MLP: ``q = W_L relu(... relu(W_1 x + b_1) ...) + b_L`` (+ the heuristic prior when
    ``residual_scale`` > 0)."""

    def __init__(self, weights: list[np.ndarray], biases: list[np.ndarray],
                 metadata: dict[str, str] | None = None, residual_scale: float = 0.0, residual_in: str = "q"):
        if not weights or len(weights) != len(biases):
            raise ValueError("a Q-network needs at least one layer and one bias per weight")
        self._wt: list[np.ndarray] = []  # transposed (in, out) so that q = x @ W.T is one contiguous matmul
        self._b: list[np.ndarray] = []
        prev = None
        for i, (w, b) in enumerate(zip(weights, biases, strict=True)):
            w = np.asarray(w)
            b = np.asarray(b)
            if w.ndim != 2 or b.shape != (w.shape[0],):
                raise ValueError(f"layer {i}: weight {w.shape} and bias {b.shape} do not form a linear layer")
            if prev is not None and w.shape[1] != prev:
                raise ValueError(f"layer {i}: takes {w.shape[1]} inputs but the previous layer gives {prev}")
            if not (np.isfinite(w).all() and np.isfinite(b).all()):
                raise ValueError(f"layer {i}: weights are not all finite")
            prev = w.shape[0]
            self._wt.append(np.ascontiguousarray(w.T, dtype=np.float32))
            self._b.append(np.ascontiguousarray(b, dtype=np.float32))
        self.obs_dim = int(self._wt[0].shape[0])
        self.n_actions = int(self._wt[-1].shape[1])
        self.hidden = [int(w.shape[1]) for w in self._wt[:-1]]
        self.rows_evaluated = 0  # observations the network has run on (benchmarks read it: emberswarm.bench.ceiling)
        self.metadata = dict(metadata or {})
        self.residual_scale = np.float32(residual_scale)
        if residual_in not in ("q", "choice"):
            raise ValueError(f"residual_in = {residual_in!r} is not 'q' or 'choice'")
        self.residual_in = residual_in
        if not (np.isfinite(self.residual_scale) and self.residual_scale >= 0):
            raise ValueError(f"residual_scale = {residual_scale} must be a finite number >= 0")
        if self.residual_scale > 0 and (self.obs_dim, self.n_actions) != (OBS_DIMS["guided"], 8):
            raise ValueError(f"a residual network needs the guided input ({OBS_DIMS['guided']}) and 8 moves, "
                             f"not {self.obs_dim} inputs and {self.n_actions} outputs")
        for key, value in (("obs_dim", self.obs_dim), ("n_actions", self.n_actions)):
            if key in self.metadata and int(self.metadata[key]) != value:
                raise ValueError(f"metadata {key} = {self.metadata[key]} but the weights give {value}")
        if "hidden" in self.metadata and json.loads(self.metadata["hidden"]) != self.hidden:
            raise ValueError(f"metadata hidden = {self.metadata['hidden']} "
                             f"but the weights give {self.hidden}")

    @classmethod
    def from_arrays(cls, arrays: dict[str, np.ndarray],
                    metadata: dict[str, str] | None = None) -> NumpyQNetwork:
        """Build from ``{"layers.0.weight": ..., "layers.0.bias": ..., ...}`` (torch state_dict layout)."""
        layers: dict[int, dict[str, np.ndarray]] = {}
        arrays = dict(arrays)
        residual = arrays.pop(RESIDUAL_KEY, None)
        choice = arrays.pop(RESIDUAL_CHOICE_KEY, None)
        if residual is not None and np.shape(residual) != (1,):
            raise ValueError(f"{RESIDUAL_KEY} must be one number, got shape {np.shape(residual)}")
        if choice is not None and residual is None:
            raise ValueError(f"{RESIDUAL_CHOICE_KEY} without {RESIDUAL_KEY}")
        for key, value in arrays.items():
            m = _KEY.match(key)
            if m is None:
                raise ValueError(f"unexpected array {key!r} in a Q-network (expected layers.<i>.weight/bias)")
            layers.setdefault(int(m.group(1)), {})[m.group(2)] = value
        order = sorted(layers)
        for i in order:
            if set(layers[i]) != {"weight", "bias"}:
                raise ValueError(f"layer {i} needs both a weight and a bias, got {sorted(layers[i])}")
        return cls([layers[i]["weight"] for i in order], [layers[i]["bias"] for i in order], metadata,
                   0.0 if residual is None else float(residual[0]), "q" if choice is None else "choice")

    @classmethod
    def load(cls, path: str | Path) -> NumpyQNetwork:
        """Read a ``policy.safetensors`` file (weights and its string metadata)."""
        from safetensors import safe_open
        from safetensors.numpy import load_file

        path = str(path)
        with safe_open(path, framework="numpy") as f:
            metadata = f.metadata() or {}
        return cls.from_arrays(load_file(path), metadata)

    def arrays(self) -> dict[str, np.ndarray]:
        """The weights in the torch state_dict layout (what :meth:`from_arrays` takes)."""
        out = {}
        for i, (wt, b) in enumerate(zip(self._wt, self._b, strict=True)):
            out[f"layers.{2 * i}.weight"] = np.ascontiguousarray(wt.T)
            out[f"layers.{2 * i}.bias"] = b.copy()
        if self.residual_scale > 0:
            out[RESIDUAL_KEY] = np.array([self.residual_scale], dtype=np.float32)
            if self.residual_in == "choice":
                out[RESIDUAL_CHOICE_KEY] = np.ones(1, dtype=np.float32)
        return out

    @property
    def flop_per_row(self) -> int:
        """Floating-point operations of one observation's forward pass: a multiply and an add per weight."""
        return 2 * sum(int(wt.size) for wt in self._wt)

    def q_values(self, obs: np.ndarray) -> np.ndarray:
        """Q-values ``(M, n_actions)`` float32 of observations ``(M, obs_dim)`` (or one row)."""
        x = np.asarray(obs, dtype=np.float32)
        single = x.ndim == 1
        if single:
            x = x[None, :]
        if x.ndim != 2 or x.shape[1] != self.obs_dim:
            raise ValueError(f"observations must have shape (M, {self.obs_dim}), got {np.shape(obs)}")
        self.rows_evaluated += x.shape[0]
        last = len(self._wt) - 1
        q = x
        for i, (wt, b) in enumerate(zip(self._wt, self._b, strict=True)):
            q = q @ wt
            q += b
            if i < last:
                np.maximum(q, 0.0, out=q)
        if self.residual_scale > 0 and self.residual_in == "q":
            q += residual_prior(x, self.residual_scale)
        return q[0] if single else q

    def acting_values(self, obs: np.ndarray) -> np.ndarray:
        """``(M, n_actions)``: what the network's move maximises, Q(s, a), plus the heuristic prior where it
        sits outside Q (residual_in = choice)."""
        x = np.atleast_2d(obs)
        q = self.q_values(x)
        if self.residual_scale > 0 and self.residual_in == "choice":
            q = q + residual_prior(np.asarray(x, dtype=np.float32), self.residual_scale)
        return q

    def greedy(self, obs: np.ndarray) -> np.ndarray:
        """argmax_a Q(s, a) per row, ``(M,)`` int64 (ties go to the lowest action id); with the prior outside Q
        (residual_in = choice), argmax_a [Q(s, a) + prior(s, a)]."""
        return np.argmax(self.acting_values(obs), axis=1).astype(np.int64)

    def act(self, features: np.ndarray, u_explore: np.ndarray, u_action: np.ndarray,
            epsilon: float) -> np.ndarray:
        """epsilon-greedy actions ``(M,)`` int64 from caller-supplied uniforms in [0, 1).

        Row m explores where ``u_explore[m] < epsilon`` and then takes ``floor(u_action[m] * n_actions)``;
        otherwise it takes the greedy action.  Supplying the uniforms keeps the caller in charge of the
        random streams (the same numbers in-process and in a drone process give the same actions).
        """
        features = np.atleast_2d(features)
        m = features.shape[0]
        u_explore = np.asarray(u_explore, dtype=np.float64).reshape(-1)
        u_action = np.asarray(u_action, dtype=np.float64).reshape(-1)
        if u_explore.shape != (m,) or u_action.shape != (m,):
            raise ValueError(f"need {m} uniforms each, got u_explore {u_explore.shape}, "
                             f"u_action {u_action.shape}")
        explore = u_explore < epsilon
        if not explore.any():
            return self.greedy(features)
        # The exploring rows need no Q-values (a quarter of them at train.eps_start): the network runs on the
        # others only, each row's product the same as in the whole matrix.
        actions = np.minimum(np.floor(u_action * self.n_actions), self.n_actions - 1).astype(np.int64)
        greedy = ~explore
        if greedy.any():
            actions[greedy] = self.greedy(features[greedy])
        return actions
