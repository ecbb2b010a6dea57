"""The one typed configuration of EmberSwarm.

Defaults are the paper's Table 1 plus the documented choices of ``shared/PAPER.md`` for what the paper
leaves unspecified.  Every number the simulator, the policies and the trainer use lives here; code reads
it from a :class:`Config`, never from a literal.  A scenario TOML file overrides any subset of keys;
unknown keys, wrong types and out-of-range values fail at load with a message naming the key.
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from core.base import disc_count, smallest_radius

# The policies a drone can fly (agent.factory builds them), and `sim` may also fly none: declared once, here
# in the numpy-free bottom layer, because the CLI lists them before any numpy is imported.
POLICIES = ("heuristic", "levy", "rl", "hg")
ALGOS = ("none", *POLICIES)


class ConfigError(ValueError):
    """A scenario or CLI value is invalid; the message names the key and the allowed range."""


def param(default: Any, doc: str, lo: float | None = None, hi: float | None = None,
          choices: tuple | None = None, lo_open: bool = False, hi_open: bool = False) -> Any:
    """A config field with its documentation and allowed range (checked by :func:`validate`)."""
    meta = {"doc": doc, "lo": lo, "hi": hi, "choices": choices, "lo_open": lo_open, "hi_open": hi_open}
    if isinstance(default, (list, dict)):
        return field(default_factory=lambda: type(default)(default), metadata=meta)
    return field(default=default, metadata=meta)


@dataclass
class WorldConfig:
    grid: int = param(300, "grid side N (cells); the world is N x N", lo=8, hi=4096)
    ticks: int = param(600, "ticks per episode", lo=1, hi=1_000_000)
    seed: int = param(0, "base seed; episode k uses a seed derived from (seed, k) only", lo=0, hi=2**63 - 1)
    ignitions: int | list = param(
        6, "number of random ignition clusters, or an explicit list of [x, y] cells", lo=0, hi=10_000)
    cluster_radius: int = param(1, "radius (cells, Chebyshev) of each random ignition cluster", lo=0, hi=50)
    ignition_min_base_distance: int = param(
        40, "random clusters start at least this far (cells) from the base centre", lo=0, hi=4096)


@dataclass
class FireConfig:
    temperature_c: float = param(25.0, "air temperature T (degrees C)", lo=-40, hi=60)
    humidity_pct: float = param(40.0, "relative humidity h (%)", lo=0, hi=100)
    wind_speed_ms: float = param(3.0, "wind speed V (m/s)", lo=0, hi=60)
    wind_from_deg: float = param(
        270.0, "meteorological wind direction: where the wind comes FROM (270 = from the west)", lo=0, hi=360)
    coef_temperature: float = param(0.03, "a in R0 = a*T + b*W + c*(100-h) + d (Wang Zhengfei)", lo=0, hi=10)
    coef_wind: float = param(0.05, "b in R0 (W = wind force on the Beaufort scale)", lo=0, hi=10)
    coef_humidity: float = param(0.01, "c in R0", lo=0, hi=10)
    r0_offset: float = param(-0.3, "d in R0", lo=-10, hi=10)
    wind_factor: float = param(0.1783, "Kw = exp(wind_factor * V * cos(theta))", lo=0, hi=10)
    slope_factor: float = param(3.533, "Kphi = exp(+-slope_factor * tan(phi)^slope_exponent)", lo=0, hi=20)
    slope_exponent: float = param(1.2, "exponent on tan(phi) in Kphi", lo=0, hi=5)
    spread_scale: float = param(
        0.011, "ticks-per-cell conversion: P(ignite from one neighbour) = 1 - exp(-spread_scale * R / dist)",
        lo=0, hi=100)
    max_spread_prob: float = param(0.95, "upper clip of the per-neighbour ignition probability", lo=0, hi=1)


@dataclass
class TerrainConfig:
    kind: str = param("flat", "terrain elevation model", choices=("flat", "incline", "hills"))
    slope_deg: float = param(0.0, "slope of the inclined plane (degrees)", lo=0, hi=60, hi_open=True)
    uphill_toward_deg: float = param(
        0.0, "compass bearing the incline rises toward (0 = north, 90 = east)", lo=0, hi=360)
    cell_size_m: float = param(10.0, "side of one cell in metres (turns elevation into slope)", lo=0.01,
                               hi=10_000)
    hills: int = param(8, "number of Gaussian hills (kind = hills)", lo=0, hi=1000)
    hill_height_m: float = param(60.0, "peak height of each hill (m)", lo=0, hi=5000)
    hill_radius_cells: float = param(25.0, "standard deviation of each hill (cells)", lo=0.5, hi=4096)


@dataclass
class VegetationConfig:
    kind: str = param("mixed", "vegetation type; mixed draws grass/shrub/forest per cell",
                      choices=("grass", "shrub", "forest", "mixed"))
    density: float = param(0.9, "fraction of cells that carry vegetation; the rest never burn", lo=0, hi=1)
    fuel_factor: dict = param(
        {"grass": 1.6, "shrub": 1.2, "forest": 1.0},
        "Ks, the fuel (combustibility) factor of each vegetation type")
    burn_ticks: dict = param(
        {"grass": 12, "shrub": 25, "forest": 45},
        "ticks a cell of each type burns before it burns out (state 3)")
    mixed_weights: dict = param(
        {"grass": 0.3, "shrub": 0.4, "forest": 0.3}, "share of each type when kind = mixed")
    patch_cells: float = param(12.0, "correlation length (cells) of vegetation patches", lo=0, hi=4096)


@dataclass
class DroneConfig:
    count: int = param(50, "number of drones N_a", lo=0, hi=250)
    payload: int = param(40, "extinguishing balls per sortie", lo=0, hi=255)
    cooldown_ticks: int = param(5, "ticks between two drops", lo=0, hi=255)
    detect_radius: int = param(3, "fire detection radius r_detect (cells, square window)", lo=1, hi=3)
    suppress_radius: int = param(2, "suppression radius r_ext (cells, square window)", lo=0, hi=3)
    seen_radius: int = param(
        3, "radius of the square footprint a drone marks as seen each tick (2 = the paper's 5x5 window); "
        "docs/RESULTS.md 'Sensing' calibrates it on Fig. 7", lo=0, hi=7)
    move_cost: float = param(0.001, "battery fraction used by one move", lo=0, hi=1)
    hover_cost: float = param(0.0005, "battery fraction used by a tick without a move", lo=0, hi=1)
    return_battery: float = param(0.5, "below this battery fraction the drone returns to base", lo=0, hi=1)
    return_when_empty: bool = param(True, "also return to base when the payload is used up")
    base_x: int = param(8, "base centre x (cells from the west edge)", lo=0, hi=4095)
    base_y: int = param(8, "base centre y (cells from the south edge)", lo=0, hi=4095)
    base_radius: float = param(6.0, "base radius (cells); drones start, refuel and reload inside it; when not "
                               "set and too small for drones.count, widened to the smallest that holds them",
                               lo=0.5, hi=4096)


@dataclass
class PheromoneConfig:
    mu_fire: float = param(0.1, "diffusion rate mu of rho_fire (Eq. 4)", lo=0, hi=1)
    mu_cov: float = param(0.1, "diffusion rate mu of rho_cov (Eq. 4)", lo=0, hi=1)
    evap_fire: float = param(0.95, "evaporation coefficient of rho_fire", lo=0, hi=1, lo_open=True, hi_open=True)
    evap_cov: float = param(0.995, "evaporation coefficient of rho_cov", lo=0, hi=1, lo_open=True, hi_open=True)
    cap: float = param(5.0, "upper cap of both fields (Fig. 7: rho_fire max = 5.00)", lo=0, hi=65.0)
    fire_deposit: float = param(1.0, "delta rho_fire added on every burning cell a drone detects", lo=0, hi=65)
    cov_deposit: float = param(0.1, "delta rho_cov added per tick on every cell a drone scans", lo=0, hi=65)
    cov_deposit_radius: int = param(
        2, "rho_cov goes on the cells 'visited or scanned' (Fig. 9): this square radius around the drone",
        lo=0, hi=3)
    boundary: str = param(
        "absorbing", "Eq. 4 at the grid's border: absorbing (the share diffused off the grid is lost, so "
        "rho_cov thins there and repels less) or reflecting (no diffusion out of the grid: a border cell keeps "
        "the share it would send off it)", choices=("absorbing", "reflecting"))


@dataclass
class HeuristicConfig:
    w_cov: float = param(1.0, "W_cov (Eq. 2)", lo=0, hi=1e6)
    w_fire: float = param(2.0, "W_fire", lo=0, hi=1e6)
    w_sep: float = param(10.0, "W_sep", lo=0, hi=1e6)
    h_new: float = param(0.05, "H_new (weight of never-seen cells in the 5x5 patch)", lo=-1e6, hi=1e6)
    h_old: float = param(-0.05, "H_old (weight of already-seen cells)", lo=-1e6, hi=1e6)
    count_radius: int = param(
        3, "radius of the window around each candidate cell in which N_new / N_old are counted (2 = the "
        "paper's 5x5 patch; equal to drones.seen_radius it counts what the move would reveal)", lo=0, hi=7)
    near_safe: float = param(4.0, "near_safe in f_sep = max(0, 1 - d_min^2 / near_safe)", lo=0, hi=1e6,
                             lo_open=True)
    cov_sign: float = param(
        -1.0, "sign of the coverage term: -1 repels (our reading), +1 is the paper's printed +W_cov",
        choices=(-1.0, 1.0))
    tie_noise: float = param(0.05, "amplitude of the per-drone random tie-break added to scores", lo=0, hi=1)


@dataclass
class LevyConfig:
    beta: float = param(1.5, "Levy exponent beta (Mantegna's algorithm)", lo=0.3, hi=1.99)
    step_scale: float = param(3.0, "cells per unit Mantegna step", lo=0, hi=1e4, lo_open=True)
    max_step: int = param(60, "longest flight segment (cells)", lo=1, hi=100_000)
    coverage_bias: bool = param(
        True, "improved Levy: draw 4 headings, keep the one facing the least coverage pheromone")


@dataclass
class RewardConfig:
    kind: str = param(
        "paper", "reading of R_fire: paper (r_fire once per tick in which the drone detects or suppresses fire, "
        "Table 1) or extinguished (r_fire per burning cell the drone's own drop put out); team charges each "
        "drone r_ignite per newly ignited cell (team_scope) plus the paper's terms scaled by shaping",
        choices=("paper", "extinguished", "team"))
    team_scope: str = param(
        "global", "reward.kind = team: global (the swarm's new ignitions divided among the live drones) or local "
        "(the new ignitions within team_radius of the drone, a difference reward)", choices=("global", "local"))
    team_radius: int = param(10, "reward.kind = team, team_scope = local: Chebyshev radius R of the charged cells",
                             lo=0, hi=100_000)
    r_ignite: float = param(0.1, "reward.kind = team: charge per newly ignited cell (Table 1's per-cell scale)",
                            lo=0, hi=1e6)
    shaping: float = param(1.0, "reward.kind = team: scale of the paper's terms (R_new, R_fire, R_overlap, "
                           "R_collision, R_edge) added to the team charge; 0 = the team charge alone", lo=0, hi=1e6)
    r_new: float = param(0.1, "R_new per newly seen cell in the reward window", lo=-1e6, hi=1e6)
    r_fire: float = param(0.1, "R_fire for detecting or suppressing fire", lo=-1e6, hi=1e6)
    r_overlap: float = param(0.001, "R_overlap per already-seen cell in the reward window", lo=-1e6, hi=1e6)
    r_collision: float = param(0.2, "R_collision when another drone is within collision_radius", lo=-1e6,
                               hi=1e6)
    r_edge: float = param(1.0, "R_edge for crossing or standing on the boundary band", lo=-1e6, hi=1e6)
    window_radius: int = param(
        3, "R_new / R_overlap window radius (2 = the paper's 5x5); newly seen cells are those the footprint of "
        "drones.seen_radius marks, counted inside this window", lo=0, hi=7)
    collision_radius: int = param(1, "Chebyshev distance that counts as proximity", lo=0, hi=3)
    edge_margin: int = param(1, "cells from the boundary that count as approaching it", lo=0, hi=100)


@dataclass
class ObservationConfig:
    kind: str = param(
        "paper", "Q-network input: paper (54: position, 5x5 rho_fire, 5x5 rho_cov, payload, energy), extended "
        "(+ the 8 candidates' N_new share, the 7x7 burning mask and the 5x5 mask of other drones: 136) or guided "
        "(paper + the heuristic's score of each of the 8 moves, its pick and their N_new share: 78)",
        choices=("paper", "extended", "guided"))


@dataclass
class PolicyConfig:
    residual: bool = param(
        False, "Q = residual_scale x (the heuristic's score - the row's best score) + a learned correction, the "
        "correction's last layer starting at zero: the network starts as the heuristic and TD learns where to "
        "leave it (needs observation.kind = guided, whose inputs carry the scores); false = the paper's plain MLP")
    residual_scale: float = param(
        1.0, "policy.residual: Q units per unit of heuristic score (1 = a score point is worth one unit of "
        "reward, e.g. one cell put out under reward.kind = extinguished)", lo=0, hi=1e6, lo_open=True)
    residual_in: str = param(
        "q", "policy.residual: where the heuristic prior goes.  q = inside Q (the issue's reading: TD fits the "
        "sum, so the correction can learn to cancel the prior on every move it sees taken); choice = only where a "
        "move is chosen (acting, and a' of the TD target): Q is the MLP alone and learns the values of the "
        "anchored policy, and the prior stays an anchor", choices=("q", "choice"))

    def prior_scale(self) -> float:
        """The Q-network's residual_scale: ``residual_scale`` with policy.residual on, 0 (the plain MLP) off."""
        return self.residual_scale if self.residual else 0.0


@dataclass
class MetricsConfig:
    interval: int = param(100, "ticks per reporting interval", lo=1, hi=1_000_000)
    success_burned_limit: int = param(
        0, "a mission succeeds if fewer cells than this ignited by the last tick; 0 = use the fraction below",
        lo=0, hi=2**31)
    success_burned_fraction: float = param(
        0.05, "with success_burned_limit = 0: the limit is this share of all cells (5 % of the map)", lo=0, hi=1)

    def burned_limit(self, grid: int) -> int:
        """The success limit in cells for a grid of side ``grid``."""
        return self.success_burned_limit or int(round(self.success_burned_fraction * grid * grid))


@dataclass
class TrainConfig:
    episodes: int = param(50, "training episodes", lo=1, hi=1_000_000)
    gamma: float = param(0.98, "discount factor", lo=0, hi=1)
    lr: float = param(1e-3, "Adam learning rate", lo=0, hi=1, lo_open=True)
    batch: int = param(512, "minibatch size", lo=1, hi=1_000_000)
    target_sync: int = param(2000, "updates between target-network syncs", lo=1, hi=10**9)
    replay_size: int = param(200_000, "shared replay buffer capacity (transitions)", lo=1, hi=10**9)
    eps_start: float = param(0.25, "epsilon at the first episode", lo=0, hi=1)
    eps_end: float = param(0.05, "epsilon at the last episode (exponential decay)", lo=0, hi=1)
    # greedy: chosen on the validation set (docs/results/eval_epsilon/: 0.05 alone cost +902 cells at lambda 0.5)
    eval_epsilon: float = param(0.0, "epsilon of the rl/hg policies at evaluation (sim, run, experiment)",
                                lo=0, hi=1)
    fusion_lambda: float = param(0.5, "lambda: probability of the RL action in HG-MADQN", lo=0, hi=1)
    hidden: list = param([1024, 512], "hidden layer widths of the Q-network MLP")
    updates_per_tick: int = param(1, "gradient updates per simulation tick", lo=0, hi=1000)
    learning_starts: int = param(2048, "transitions in the buffer before the first update", lo=0, hi=10**9)
    publish_every: int = param(100, "updates between refreshes of the weights the acting drones use", lo=1,
                               hi=10**9)
    collect: str = param("hg", "experience collection: hg (Algorithm 1) or rl (pure MADQN)",
                         choices=("hg", "rl"))
    train_every: int = param(
        1, "ticks between two rounds of updates_per_tick updates (CleanRL's train_frequency; 1 = the paper's "
        "update after every tick)", lo=1, hi=10_000)
    loss: str = param("huber", "TD loss: mse (the paper's Eq. 5 squared error) or huber (smooth L1, robust to "
                      "the rare large rewards)", choices=("mse", "huber"))
    double_dqn: bool = param(True, "double DQN targets: the online network picks a', the target network rates it")
    max_grad_norm: float = param(10.0, "clip the gradient's global norm to this; 0 = no clipping", lo=0, hi=1e9)
    collect_batch: int = param(
        1, "training episodes collected at once as one batch of worlds (CleanRL's num_envs; train --batch): each "
        "tick adds collect_batch x drones transitions and runs the update cadence once, so updates per transition "
        "fall by this factor; 1 = one episode at a time", lo=1, hi=1024)
    eval_every: int = param(5, "episodes between two greedy evaluations (and after the last episode)", lo=1,
                            hi=1_000_000)
    eval_episodes: int = param(
        3, "evaluation episodes per policy, on fixed seeds disjoint from the training seeds; 0 = no evaluation",
        lo=0, hi=10_000)
    init: str = param(
        "none", "how the Q-network starts: none (random weights, the paper) or heuristic (behaviour cloning of the "
        "heuristic's moves on heuristic rollouts before DQN: DQfD pre-training, Hester et al. 2018)",
        choices=("none", "heuristic"))
    bc_episodes: int = param(4, "init = heuristic: heuristic rollouts (training seeds) whose transitions pre-train",
                             lo=1, hi=10_000)
    bc_updates: int = param(2000, "init = heuristic: pre-training updates (TD + margin) before the first DQN "
                            "episode", lo=0, hi=10**7)
    bc_margin: float = param(1.0, "init = heuristic: weight of the margin loss in the pre-training updates", lo=0,
                             hi=1e6)
    margin: float = param(0.0, "weight of DQfD's large-margin loss toward the heuristic's move, "
                          "max_a[Q(s,a) + l(a_H,a)] - Q(s,a_H); 0 = off (the paper)", lo=0, hi=1e6)
    margin_decay: float = param(1.0, "factor on the margin weight after each DQN episode (1 = constant)", lo=0,
                                hi=1)
    margin_gap: float = param(0.8, "l(a_H, a) for a != a_H in the margin loss (DQfD's 0.8)", lo=0, hi=1e6)
    precision: str = param(
        "auto", "the update's arithmetic: fp32 (the paper's), bf16 (torch.autocast: the matrix products in "
        "bfloat16 with fp32 sums; weights, loss and Adam stay fp32; acting is unchanged) or auto (bf16 on a CPU "
        "with AVX-512 BF16 or AMX units, fp32 elsewhere: trainer.host; the resolved one is in host.json)",
        choices=("fp32", "bf16", "auto"))
    fused_adam: bool = param(False, "Adam as one fused kernel over all weights (torch's fused=True: the same "
                             "algorithm, other float rounding; False = the reference loop)")


FUSION_MODES = ("coin", "gated", "score", "episode")
LAMBDA_MODES = ("coin", "episode")  # the fusion modes that read train.fusion_lambda


@dataclass
class FusionConfig:
    """How HG-MADQN (`--algo hg`) fuses the network and the heuristic when it flies (issue 43).  Training
    collects with Algorithm 1 whatever the mode.  The default, score with alpha = 1, is issue 43's choice on the
    100 validation seeds (docs/RESULTS.md, Issue 43: the lowest mean burned cells of the fusion arms); the
    paper's Algorithm 1 is ``mode = "coin"``."""

    mode: str = param(
        "score", "coin = Algorithm 1, the paper's reading: each drone each tick takes the network's move with "
        "probability train.fusion_lambda, else the heuristic's; gated = the network's greedy move where its "
        "Q-advantage over the heuristic's move exceeds fusion.threshold, else the heuristic's; score = argmax of "
        "Q + fusion.alpha x the heuristic's scores; episode = each drone draws network or heuristic once per "
        "episode, the network with probability train.fusion_lambda", choices=FUSION_MODES)
    threshold: float = param(
        0.0, "gated: Q(network's move) - Q(heuristic's move) that the network's move must exceed (Q units)",
        lo=-1e9, hi=1e9)
    alpha: float = param(1.0, "score: weight of the heuristic's scores added to Q (1 = issue 43's choice on "
                         "validation)", lo=0, hi=1e12)


LINK_DIRECTIONS = ("up", "down", "peer")
LINK_KEYS = ("loss", "latency", "jitter", "bandwidth", "range", "smoke")


@dataclass
class LinkConfig:
    mode: str = param(
        "shared", "pheromone map: shared (the paper: one world map over the link), local (each drone only its "
        "own), gossip (drones merge what drones in range broadcast)", choices=("shared", "local", "gossip"))
    loss: float = param(0.0, "probability that a map message is lost (every direction)", lo=0, hi=1)
    latency: int = param(0, "ticks a map message travels (every direction)", lo=0, hi=10_000)
    jitter: int = param(0, "latency varies uniformly by +-jitter ticks (never below 0)", lo=0, hi=10_000)
    bandwidth: int = param(0, "map messages a drone may send per tick and direction; 0 = unlimited", lo=0,
                           hi=1_000_000)
    range: float = param(
        0.0, "radio range in cells (to the base or a linked relay drone for up/down; between drones for "
        "peer); 0 = unlimited", lo=0, hi=1e6)
    smoke: float = param(0.0, "extra loss per burning cell on the line of sight", lo=0, hi=1)
    gossip_hops: int = param(
        1, "gossip: broadcasts a map report may make in all (1 = only by the drone that made it; 2 = its hearers "
        "pass it on once)", lo=1, hi=250)
    up: dict = param({}, "drone->world overrides of loss/latency/jitter/bandwidth/range/smoke ([link.up])")
    down: dict = param({}, "world->drone overrides ([link.down])")
    peer: dict = param({}, "drone->drone overrides ([link.peer])")


@dataclass
class GeoConfig:
    """Where the grid is on Earth, and in time and volts, for ground stations (`emberswarm mavlink`): the base
    cell's centre is at (base_lat, base_lon); north is +y and east is +x, one cell = terrain.cell_size_m.  The
    default origin is an arbitrary one; set yours."""
    base_lat: float = param(45.65, "latitude of the base cell's centre (degrees, WGS 84)", lo=-90, hi=90)
    base_lon: float = param(25.60, "longitude of the base cell's centre (degrees, WGS 84)", lo=-180, hi=180)
    base_alt_m: float = param(600.0, "ground altitude at the base above mean sea level (m)", lo=-500, hi=9000)
    cruise_alt_m: float = param(30.0, "flight altitude above the ground (m)", lo=0, hi=1000)
    # The paper gives no tick length; 1 s makes a drone's one cell a tick 10 m/s on the default 10 m cells.
    tick_s: float = param(1.0, "simulated seconds one tick stands for: ground stations' speeds are cells per tick "
                               "x terrain.cell_size_m / tick_s (m/s)", lo=1e-3, hi=3600)
    # A 4S LiPo (4.2 V a cell full, 3.3 V empty), the voltage linear in the drone's energy.
    battery_full_v: float = param(16.8, "battery voltage at full energy, as ground stations read it (V)", lo=0.1,
                                  hi=1000)
    battery_empty_v: float = param(13.2, "battery voltage at zero energy (V); below battery_full_v", lo=0, hi=1000)


@dataclass
class Config:
    world: WorldConfig = field(default_factory=WorldConfig)
    fire: FireConfig = field(default_factory=FireConfig)
    terrain: TerrainConfig = field(default_factory=TerrainConfig)
    vegetation: VegetationConfig = field(default_factory=VegetationConfig)
    drones: DroneConfig = field(default_factory=DroneConfig)
    pheromone: PheromoneConfig = field(default_factory=PheromoneConfig)
    heuristic: HeuristicConfig = field(default_factory=HeuristicConfig)
    levy: LevyConfig = field(default_factory=LevyConfig)
    reward: RewardConfig = field(default_factory=RewardConfig)
    observation: ObservationConfig = field(default_factory=ObservationConfig)
    policy: PolicyConfig = field(default_factory=PolicyConfig)
    metrics: MetricsConfig = field(default_factory=MetricsConfig)
    train: TrainConfig = field(default_factory=TrainConfig)
    fusion: FusionConfig = field(default_factory=FusionConfig)
    link: LinkConfig = field(default_factory=LinkConfig)
    geo: GeoConfig = field(default_factory=GeoConfig)

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)

    def replace(self, **sections: dict) -> Config:
        """A copy with some keys changed, e.g. ``cfg.replace(drones={"count": 10})``; validated."""
        data = self.to_dict()
        for name, values in sections.items():
            if name not in data:
                raise ConfigError(f"unknown config section [{name}]")
            data[name].update(values)
        return from_dict(data)


VEGETATION_TYPES = ("grass", "shrub", "forest")


def _type_ok(value: Any, default: Any) -> bool:
    if isinstance(default, bool):
        return isinstance(value, bool)
    if isinstance(default, int) and not isinstance(default, bool):
        return isinstance(value, int) and not isinstance(value, bool)
    if isinstance(default, float):
        return isinstance(value, (int, float)) and not isinstance(value, bool)
    return isinstance(value, type(default))


def _check_range(key: str, value: Any, meta: dict) -> None:
    if meta["choices"] is not None and value not in meta["choices"]:
        raise ConfigError(f"{key} = {value!r} is not allowed; choose one of {list(meta['choices'])}")
    lo, hi = meta["lo"], meta["hi"]
    if isinstance(value, (int, float)) and not isinstance(value, bool):
        if not math.isfinite(value):
            raise ConfigError(f"{key} = {value!r} must be a finite number")
        bad_lo = lo is not None and (value <= lo if meta["lo_open"] else value < lo)
        bad_hi = hi is not None and (value >= hi if meta["hi_open"] else value > hi)
        if bad_lo or bad_hi:
            left = "(" if meta["lo_open"] else "["
            right = ")" if meta["hi_open"] else "]"
            raise ConfigError(f"{key} = {value!r} is out of range; allowed {left}{lo}, {hi}{right}")


def _section_from_dict(cls: type, name: str, values: dict) -> Any:
    fields = {f.name: f for f in dataclasses.fields(cls)}
    defaults = cls()
    kwargs = {}
    for key, value in values.items():
        full = f"{name}.{key}"
        if key not in fields:
            raise ConfigError(f"unknown key {full!r}; known keys of [{name}]: {sorted(fields)}")
        default = getattr(defaults, key)
        if full == "world.ignitions":
            value = _check_ignitions(value)
        elif not _type_ok(value, default):
            raise ConfigError(f"{full} = {value!r} has type {type(value).__name__}; "
                              f"expected {type(default).__name__}")
        if isinstance(default, float) and isinstance(value, int):
            value = float(value)
        if isinstance(value, (int, float)) and not isinstance(value, bool):
            _check_range(full, value, fields[key].metadata)
        elif isinstance(value, str):
            _check_range(full, value, fields[key].metadata)
        kwargs[key] = value
    return cls(**kwargs)


def _check_ignitions(value: Any) -> int | list:
    if isinstance(value, bool):
        raise ConfigError("world.ignitions must be a count or a list of [x, y] cells, not a bool")
    if isinstance(value, int):
        if value < 0:
            raise ConfigError(f"world.ignitions = {value} is out of range; allowed [0, 10000]")
        return value
    if isinstance(value, (list, tuple)):
        cells = []
        for cell in value:
            ok = (isinstance(cell, (list, tuple)) and len(cell) == 2
                  and all(isinstance(c, int) and not isinstance(c, bool) for c in cell))
            if not ok:
                raise ConfigError(f"world.ignitions entry {cell!r} must be an [x, y] pair of integers")
            cells.append([int(cell[0]), int(cell[1])])
        return cells
    raise ConfigError(f"world.ignitions = {value!r} must be a count or a list of [x, y] cells")


def _check_cross(cfg: Config) -> None:
    """Checks that involve more than one key."""
    g = cfg.world.grid
    for x, y in cfg.world.ignitions if isinstance(cfg.world.ignitions, list) else []:
        if not (0 <= x < g and 0 <= y < g):
            raise ConfigError(f"world.ignitions cell [{x}, {y}] is outside the {g}x{g} grid; allowed [0, {g - 1}]")
    if not (0 <= cfg.drones.base_x < g and 0 <= cfg.drones.base_y < g):
        raise ConfigError(f"drones.base_x/base_y = ({cfg.drones.base_x}, {cfg.drones.base_y}) "
                          f"is outside the {g}x{g} grid")
    veg = cfg.vegetation
    for key in ("fuel_factor", "burn_ticks", "mixed_weights"):
        table = getattr(veg, key)
        if set(table) != set(VEGETATION_TYPES):
            raise ConfigError(f"vegetation.{key} must have exactly the keys {list(VEGETATION_TYPES)}; "
                              f"got {sorted(table)}")
        for k, v in table.items():
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v < 0:
                raise ConfigError(f"vegetation.{key}.{k} = {v!r} must be a number >= 0")
    for k, v in veg.burn_ticks.items():
        if not isinstance(v, int) or v < 1:
            raise ConfigError(f"vegetation.burn_ticks.{k} = {v!r} must be an integer >= 1")
    if sum(veg.mixed_weights.values()) <= 0:
        raise ConfigError("vegetation.mixed_weights must not all be zero")
    _check_link(cfg.link)
    hidden = cfg.train.hidden
    if not hidden or not all(isinstance(h, int) and not isinstance(h, bool) and 1 <= h <= 65536 for h in hidden):
        raise ConfigError(f"train.hidden = {hidden!r} must be a non-empty list of integers in [1, 65536]")
    if cfg.train.eps_end > cfg.train.eps_start:
        raise ConfigError(f"train.eps_end = {cfg.train.eps_end} must not exceed train.eps_start = "
                          f"{cfg.train.eps_start}")
    if cfg.policy.residual and cfg.observation.kind != "guided":
        raise ConfigError(f"policy.residual = true needs observation.kind = 'guided' (the heuristic's scores are "
                          f"its inputs), not {cfg.observation.kind!r}")
    if cfg.geo.battery_empty_v >= cfg.geo.battery_full_v:
        raise ConfigError(f"geo.battery_empty_v = {cfg.geo.battery_empty_v} must be below geo.battery_full_v = "
                          f"{cfg.geo.battery_full_v}")


def _check_link(link: LinkConfig) -> None:
    fields = {f.name: f for f in dataclasses.fields(LinkConfig)}
    for direction in LINK_DIRECTIONS:
        overrides = getattr(link, direction)
        for key, value in overrides.items():
            full = f"link.{direction}.{key}"
            if key not in LINK_KEYS:
                raise ConfigError(f"unknown key {full!r}; known keys of [link.{direction}]: {list(LINK_KEYS)}")
            default = getattr(link, key)
            if not _type_ok(value, default):
                raise ConfigError(f"{full} = {value!r} has type {type(value).__name__}; "
                                  f"expected {type(default).__name__}")
            _check_range(full, value, fields[key].metadata)
            if isinstance(default, float):
                overrides[key] = float(value)


def parse_link_spec(spec: str) -> dict:
    """``loss=0.3,latency=5,up.loss=0.1,mode=gossip`` (the CLI's --link) -> a [link] table."""
    out: dict = {}
    for item in filter(None, (part.strip() for part in spec.split(","))):
        if "=" not in item:
            raise ConfigError(f"--link entry {item!r} must be key=value (e.g. loss=0.3,latency=5)")
        key, raw = (t.strip() for t in item.split("=", 1))
        try:
            value: Any = tomllib.loads(f"v = {raw}")["v"]
        except tomllib.TOMLDecodeError:
            value = raw  # a bare word such as mode=gossip
        direction, _, name = key.rpartition(".")
        if direction:
            if direction not in LINK_DIRECTIONS:
                raise ConfigError(f"--link key {key!r}: direction must be one of {list(LINK_DIRECTIONS)}")
            out.setdefault(direction, {})[name] = value
        else:
            out[name] = value
    return out


def from_dict(data: dict) -> Config:
    """Build and validate a Config from nested dicts (a parsed TOML file); missing keys keep defaults."""
    if not isinstance(data, dict):
        raise ConfigError("a scenario must be a table of sections")
    classes = {f.name: type(getattr(Config(), f.name)) for f in dataclasses.fields(Config)}
    sections = {}
    for name, values in data.items():
        if name not in classes:
            raise ConfigError(f"unknown config section [{name}]; known sections: {sorted(classes)}")
        if not isinstance(values, dict):
            raise ConfigError(f"[{name}] must be a table of keys, got {values!r}")
        sections[name] = _section_from_dict(classes[name], name, values)
    cfg = Config(**sections)
    _check_cross(cfg)
    return cfg


def load(path: str | Path | None = None, overrides: dict | None = None) -> Config:
    """Load a scenario TOML (or the defaults when ``path`` is None) and apply ``overrides``.

    ``overrides`` maps section -> {key: value}; ``None`` values are skipped, so CLI flags that were not
    given leave the scenario's values alone.
    """
    data: dict = {}
    if path is not None:
        p = Path(path)
        try:
            data = tomllib.loads(p.read_text())
        except FileNotFoundError:
            raise ConfigError(f"scenario file {str(p)!r} does not exist") from None
        except tomllib.TOMLDecodeError as err:
            raise ConfigError(f"scenario file {str(p)!r} is not valid TOML: {err}") from None
    for section, values in (overrides or {}).items():
        for key, value in values.items():
            if value is None:
                continue
            table = data.setdefault(section, {})
            if isinstance(value, dict) and isinstance(table.get(key), dict):
                table[key] = {**table[key], **value}  # e.g. --link up.loss=... keeps [link.up] latency
            else:
                table[key] = value
    cfg = from_dict(data)
    if "base_radius" not in data.get("drones", {}):  # not chosen: wide enough for the swarm
        cfg = fit_base_radius(cfg)
    return cfg


def fit_base_radius(cfg: Config) -> Config:
    """``cfg`` with a base that holds its swarm: the smallest radius (core.base.smallest_radius) whose disc
    holds a cell for each drone, where the one it has holds fewer; else ``cfg`` itself (no result of a
    config that ran before changes: such a config stopped at the world's check instead)."""
    d = cfg.drones
    if disc_count(d.base_x, d.base_y, d.base_radius, cfg.world.grid) >= d.count:
        return cfg
    wider = smallest_radius(d.base_x, d.base_y, cfg.world.grid, d.count)
    return cfg if not math.isfinite(wider) else cfg.replace(drones={"base_radius": max(wider, d.base_radius)})


def base_radius_note(cfg: Config) -> str | None:
    """The one line a command says when load() widened the base (the default radius holds fewer cells than
    the drones); None when it did not."""
    d, default = cfg.drones, DroneConfig().base_radius
    held = disc_count(d.base_x, d.base_y, default, cfg.world.grid)
    if d.base_radius <= default or held >= d.count:
        return None
    return (f"drones.base_radius = {default} holds {held} cells, too few for {d.count} drones: using "
            f"{d.base_radius:g}, the smallest radius that holds them (set drones.base_radius to choose one)")


def reference_table() -> str:
    """Markdown table of every key, its default and its allowed values (docs/CONFIG.md)."""
    rows = ["| key | default | allowed | meaning |", "|---|---|---|---|"]
    cfg = Config()
    for section in dataclasses.fields(Config):
        sub = getattr(cfg, section.name)
        for f in dataclasses.fields(sub):
            m = f.metadata
            if m.get("choices") is not None:
                allowed = " / ".join(str(c) for c in m["choices"])
            elif m.get("lo") is not None or m.get("hi") is not None:
                left = "(" if m["lo_open"] else "["
                right = ")" if m["hi_open"] else "]"
                allowed = f"{left}{m['lo']}, {m['hi']}{right}"
            else:
                allowed = ""
            default = getattr(sub, f.name)
            rows.append(f"| `{section.name}.{f.name}` | `{default!r}` | {allowed} | {m.get('doc', '')} |")
    return "\n".join(rows) + "\n"


def from_args(args: Any) -> Config:
    """The config of a command's parsed arguments: ``--config FILE`` with the overrides the commands share
    (``--ticks``, ``--grid``, ``--seed``, ``--drones``, ``--lam``, ``--link``), each only where given."""
    overrides: dict[str, dict] = {
        "world": {"ticks": getattr(args, "ticks", None), "grid": getattr(args, "grid", None),
                  "seed": getattr(args, "seed", None)},
        "drones": {"count": getattr(args, "drones", None)},
    }
    if getattr(args, "lam", None) is not None:
        overrides["train"] = {"fusion_lambda": args.lam}
    if getattr(args, "link", None):
        overrides["link"] = parse_link_spec(args.link)
    cfg = load(getattr(args, "config", None), overrides)
    if getattr(args, "lam", None) is not None and cfg.fusion.mode not in LAMBDA_MODES:
        cfg = cfg.replace(fusion={"mode": "coin"})  # --lambda asks for a lambda fusion: Algorithm 1's coin
    return cfg
