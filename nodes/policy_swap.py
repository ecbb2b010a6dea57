"""A drone process's weights (one job of nodes.agent.AgentNode): taken only from the trainer's authenticated
sender, decoded and judged in one place, swapped into the flown policy between ticks.

The Zenoh callbacks (:meth:`PolicySwap.on_policy`, :meth:`PolicySwap.on_trainer_alive`) run on Zenoh's
threads and keep only the newest opened payload; the drone loop takes it (:meth:`PolicySwap.first_policy`
while it waits for weights, :meth:`PolicySwap.maybe_swap` between ticks).
"""

from __future__ import annotations

import threading
import time

import zenoh

from core.observation import OBS_DIMS, observation_kind
from protocol import constants as C
from protocol import payloads
from protocol.envelope import PayloadAuth
from protocol.errors import ProtocolError

# How long a drone without a policy file waits for a trainer to appear (it may still be importing torch) ...
TRAINER_WAIT_S = 60.0
# ... and then for its first weights
FIRST_WEIGHTS_S = 120.0
POLL_S = 0.2  # how often the wait for the first weights looks
TRAINER = frozenset({C.SYSID_TRAINER})  # the only sender of weights


def policy_version_refusal(current: int, version: int) -> tuple[str, str] | None:
    """Why a policy of ``version`` may not replace the one flown at ``current`` (0: none yet), or None."""
    if version > C.POLICY_VERSION_MAX:
        return "version_range", f"policy version {version} > {C.POLICY_VERSION_MAX} (EMBER_ACTION's uint32)"
    if current and version - current > C.POLICY_VERSION_STEP_MAX:
        return "version_step", f"policy version {version} jumps more than {C.POLICY_VERSION_STEP_MAX} above {current}"
    return None


class PolicySwap:
    """The newest weights the trainer sent on ``key``, judged once: ``auth`` counts what it refuses (by
    reason, ``refused`` logs it), ``stats`` the malformed payloads and the swaps."""

    def __init__(self, auth: PayloadAuth, key: str, stats: dict, log, refused) -> None:
        self.auth, self.key, self.stats, self.log, self.refused = auth, key, stats, log, refused
        self.trainer_alive = threading.Event()
        self.lock = threading.Lock()
        self.newest: bytes | None = None  # the newest opened payload, not yet taken

    # ------------------------------------------------------------------ Zenoh callbacks
    def on_policy(self, sample) -> None:
        """Weights only from the trainer's authenticated sender; the version is judged when taken."""
        try:
            _, payload = self.auth.open(self.key, sample.payload.to_bytes(), senders=TRAINER)
        except ProtocolError as err:
            self.refused(err)
            return
        with self.lock:
            self.newest = payload

    def on_trainer_alive(self, sample) -> None:
        (self.trainer_alive.set if sample.kind == zenoh.SampleKind.PUT else self.trainer_alive.clear)()

    # ------------------------------------------------------------------ the drone loop
    def take(self) -> bytes | None:
        with self.lock:
            raw, self.newest = self.newest, None
        return raw

    def decoded(self, raw: bytes, current: int | None):
        """(version, network) of an opened policy payload that may replace the policy flown at version
        ``current`` (None: none flown yet, any version within range); None when it may not: malformed (counted
        in stats, logged), not newer (ignored) or out of range or step (counted by reason).  The one place a
        policy payload is decoded and judged, for the first policy and every swap."""
        from agent.qnetwork import NumpyQNetwork

        try:
            version, tensors = payloads.decode_policy(raw)
            qnet = NumpyQNetwork.from_arrays(tensors)
        except (ProtocolError, ValueError) as err:
            self.stats["rejected"]["policy"] = self.stats["rejected"].get("policy", 0) + 1
            self.log(f"rejected policy payload: {err}")
            return None
        if current is not None and version <= current:
            return None
        why = policy_version_refusal(current or 0, version)
        if why is not None:
            self.auth.count(why[0])
            self.refused(ProtocolError(*why))
            return None
        return version, qnet

    def first_policy(self, cfg, algo: str, policy_path: str | None, stop: threading.Event):
        """The policy of ``algo``: from its file, or, for rl/hg without one while a trainer is alive, from the
        trainer's first weights that pass :meth:`decoded`."""
        from agent.factory import make_policy

        try:
            return make_policy(algo, cfg, policy_path=policy_path)
        except FileNotFoundError:
            if algo not in ("rl", "hg") or not self.trainer_alive.wait(TRAINER_WAIT_S):
                raise
            self.log("no policy file: waiting for weights from the trainer")
            from agent.learned import hg_policy, rl_policy

            deadline = time.monotonic() + FIRST_WEIGHTS_S
            while time.monotonic() < deadline and not stop.is_set():
                raw = self.take()
                if raw is None:
                    time.sleep(POLL_S)
                    continue
                taken = self.decoded(raw, None)
                if taken is None:
                    continue
                version, qnet = taken
                pol = rl_policy(cfg, qnet) if algo == "rl" else hg_policy(cfg, qnet)
                pol.policy_version = version
                return pol
            raise

    def maybe_swap(self, policy, on_new_input) -> None:
        """The newest weights into ``policy`` (an rl/hg policy; others are left alone) when they may replace
        its own; ``on_new_input()`` first when they read another observation kind than the flown network (the
        transitions in flight hold the old features, which the trainer cannot learn from)."""
        raw = self.take()
        if raw is None or not hasattr(policy, "qnet"):
            return
        taken = self.decoded(raw, getattr(policy, "policy_version", 0))
        if taken is None:
            return
        version, qnet = taken
        if qnet.n_actions != policy.qnet.n_actions or qnet.obs_dim not in OBS_DIMS.values():
            self.log(f"rejected policy payload: {qnet.obs_dim} inputs and {qnet.n_actions} actions fit no "
                     f"observation kind {OBS_DIMS} with {policy.qnet.n_actions} actions")
            return
        if qnet.obs_dim != policy.qnet.obs_dim:  # e.g. the shipped network reads "guided" features, a fresh
            # trainer the scenario's observation.kind
            self.log(f"the trainer's network reads {observation_kind(qnet.obs_dim)!r} features, not "
                     f"{observation_kind(policy.qnet.obs_dim)!r}: transitions in flight dropped")
            on_new_input()
        policy.qnet = qnet
        policy.policy_version = version
        self.stats["policy_swaps"] += 1
