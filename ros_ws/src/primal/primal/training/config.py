"""Training configuration: one dataclass, every field documented, saved beside every checkpoint."""

from __future__ import annotations

import json
import os
from dataclasses import asdict, dataclass, field, fields

import yaml

from ..errors import InputError
from ..instances import MAP_KINDS
from ..policy.network import NetConfig


def _has_type(value, annotation: str) -> bool:
    """Whether a YAML value fits a field annotation such as ``int``, ``float | None`` or ``list[int]``."""
    for option in annotation.replace(" ", "").split("|"):
        if option == "None" and value is None:
            return True
        if option == "bool" and isinstance(value, bool):
            return True
        if option == "int" and isinstance(value, int) and not isinstance(value, bool):
            return True
        if option == "float" and isinstance(value, (int, float)) and not isinstance(value, bool):
            return True
        if option == "str" and isinstance(value, str):
            return True
        if option.startswith("list[") and isinstance(value, list):
            inner = option[5:-1]
            return all(_has_type(v, inner) for v in value)
        if option not in ("None", "bool", "int", "float", "str") and not option.startswith("list["):
            return True  # a type this check does not know: left to the dataclass
    return False


@dataclass
class TrainConfig:
    seed: int = 0
    """Seed of every random draw (worlds, action sampling, network initialisation)."""
    net: NetConfig = field(default_factory=NetConfig)
    """Network widths (the paper: conv 128/256, hidden 512, LSTM 512)."""
    distance_cap: float | None = 75.0
    """Goal distance cap in the observation, used in training and at test time alike."""
    num_envs: int = 3
    """Environments stepped in parallel (the paper: 3)."""
    num_agents: int | list[int] = 8
    """Agents per environment: a number (the paper: 8) or an inclusive [min, max] range, drawn log-uniformly."""
    team_share_max: float | None = None
    """Most agents per free cell of a world, capping a team drawn from a range (None = no cap)."""
    sizes: list[int] = field(default_factory=lambda: [10, 40, 70])
    """World sides to draw from (the paper: 10, 40, 70)."""
    size_weights: list[float] = field(default_factory=lambda: [2.0, 1.0, 1.0])
    """Relative probabilities of the sides (the paper: 10-worlds twice as likely)."""
    density_mode: float = 0.33
    """Peak of the triangular obstacle-density distribution on [0, 0.5]."""
    map_kinds: list[str] = field(default_factory=lambda: ["random"])
    """World kinds to draw from: random (the paper's), maze, warehouse (layouts drawn too)."""
    map_kind_weights: list[float] = field(default_factory=lambda: [1.0])
    """Relative probabilities of the world kinds."""
    imitation_probability: float = 0.5
    """Probability that a round is an imitation (expert demonstration) round."""
    imitation_batch: int = 0
    """Demonstrations per imitation round (0 = num_envs, as the paper; more uses the CPU better)."""
    imitation_chunk: int = 0
    """Steps per gradient update in imitation rounds (0 = update_every); shorter = more updates per demonstration."""
    imitation_rest_steps: int = -1
    """Steps an agent resting on its goal for good still counts in the imitation loss (-1 = all, as the paper)."""
    imitation_warmup_rounds: int = 0
    """Rounds at the start that are all imitation (0 = the paper: mixed from the first episode)."""
    expert: str = "odrm"
    """Planner of the demonstrations: odrm (the paper's ODrM*, inflated by expert_epsilon), lacam
    (complete and fast in crowds where ODrM* gives up; its first plan, moves executable one at a time) or lns
    (the lifelong planners' windowed MAPF-LNS: the next 16 steps, improved for expert_time_limit seconds)."""
    expert_epsilon: float = 2.0
    """Inflation of the ODrM* expert (the paper: 2)."""
    expert_time_limit: float = 5.0
    """Seconds the expert may spend on one demonstration."""
    episode_length: int = 256
    """Steps per RL episode (the paper: 256)."""
    update_every: int = 128
    """Steps between gradient updates (the paper: 128)."""
    gamma: float = 0.95
    """Discount factor (the paper: 0.95)."""
    rl_shield_patience: int | None = None
    """How RL worlds resolve their steps: None = the paper's rule (random order, a blocked move fails); a
    number = the collision shield with that patience (:mod:`primal.shield`), the agents' sampled moves its
    asks, so the policy learns from what a shielded fleet executes."""
    rl_lifelong: float = 0.0
    """Share of RL worlds run in lifelong mode (:mod:`primal.lifelong`: drawn goals, the next one on each
    arrival, the ``finish`` reward per arrival, a robot's LSTM state reset on it); they run the whole
    ``episode_length``."""
    rl_update_agents: int = 0
    """Most agents per RL gradient update, drawn afresh each segment (0 = all, as the paper): the
    rollout still steps every agent, but a 256-agent world would otherwise cost 4x a 64-agent one
    in backward passes."""
    learning_rate: float = 2e-5
    """Nadam learning rate at the start (the paper: 2e-5)."""
    lr_decay: float = 5e-5
    """Learning rate = learning_rate / sqrt(1 + lr_decay * episode)."""
    value_weight: float = 0.5
    entropy_weight: float = 0.01
    valid_weight: float = 0.5
    blocking_weight: float = 0.5
    imitation_valid_weight: float = 0.0
    """Weight of the valid-action loss in imitation rounds (0 = the paper: behaviour cloning only)."""
    grad_clip: float = 1000.0
    """Gradient-norm clip (the authors' code: 1000)."""
    rounds: int = 1000
    """Training rounds to run (a round = num_envs episodes, RL or imitation)."""
    checkpoint_every: int = 50
    """Rounds between checkpoints (model file, curves, plot)."""
    keep_snapshots: bool = False
    """Also keep each checkpoint's model file as ``snapshots/round-NNNNN.safetensors``, for choosing
    rounds afterwards and averaging them (``scripts/ship_model.py --average``)."""
    eval_every: int = 100
    """Rounds between quick success evaluations on fixed instances (0 = never)."""
    eval_instances: int = 20
    """Instances per evaluation cell."""
    eval_cells: list[list] = field(default_factory=lambda: [[10, 0.3, 4], [10, 0.3, 8], [20, 0.3, 8], [40, 0.1, 32]])
    """Evaluation cells: [side, density, agents] (the paper's random worlds, a small subset of its study),
    or [kind, side, agents] with a kind of :data:`primal.instances.MAP_KINDS` (``scripts/bench_rescue.py``'s maps)."""
    demo_dirs: list[str] = field(default_factory=list)
    """Folders of pre-generated demonstration shards to draw imitation rounds from."""
    dagger_probability: float = 0.0
    """Share of fresh demonstrations that start where the current policy, acting alone for a while, left the agents."""
    dagger_max_prefix: int = 64
    """Most steps the policy acts before the expert takes over in such a demonstration."""
    dagger_shield_patience: int | None = None
    """How the policy's steps are resolved in those prefixes: None = the paper's rule; a number = the
    collision shield with that patience (:mod:`primal.shield`), so the expert is shown the states a
    shielded fleet gets into."""
    dagger_lifelong: float = 0.0
    """Share of those prefixes run in lifelong mode (:mod:`primal.lifelong`: drawn goals, the next one on each
    arrival), the expert then planning to the goals the agents hold: states of a fleet that never settles."""
    demo_workers: int = 1
    """Background processes generating fresh demonstrations (0 = use demo_dirs only)."""
    torch_threads: int = 1
    """Threads torch may use in the training process."""
    init_from: str | None = None
    """Weights a new run starts from (a model .safetensors or a run's checkpoint.pt; None = fresh He initialisation)."""

    @classmethod
    def from_dict(cls, d: dict, where: str = "config") -> TrainConfig:
        known = {f.name: f for f in fields(cls)}
        unknown = sorted(set(d) - set(known))
        if unknown:
            raise InputError(where, f"unknown fields {unknown} (known: {sorted(known)})")
        d = dict(d)
        for name, value in d.items():
            if name != "net" and not _has_type(value, str(known[name].type)):
                raise InputError(f"{where}: {name}", f"must be {known[name].type}, got {value!r}")
        if "net" in d:
            if not isinstance(d["net"], dict):
                raise InputError(f"{where}: net", f"must be a mapping of network fields, got {d['net']!r}")
            d["net"] = NetConfig.from_dict(d["net"])
        cfg = cls(**d)
        cfg.validate(where)
        return cfg

    @classmethod
    def load(cls, path: str | os.PathLike) -> TrainConfig:
        path = os.fspath(path)
        try:
            with open(path, encoding="utf-8") as f:
                data = yaml.safe_load(f) or {}
        except FileNotFoundError:
            raise InputError(path, "no such file") from None
        except yaml.YAMLError as e:
            mark = getattr(e, "problem_mark", None)
            where = f"{path}:{mark.line + 1}" if mark else path
            raise InputError(where, f"not valid YAML ({getattr(e, 'problem', e)})") from None
        if not isinstance(data, dict):
            raise InputError(path, "a training config must be a mapping of field: value")
        return cls.from_dict(data, path)

    def validate(self, where: str = "config") -> None:
        checks = [
            (self.num_envs >= 1, "num_envs must be at least 1"),
            (self.expert in EXPERTS, f"expert must be one of {EXPERTS}"),
            (
                self.dagger_shield_patience is None or self.dagger_shield_patience >= 0,
                "dagger_shield_patience must be at least 0",
            ),
            (0.0 <= self.imitation_probability <= 1.0, "imitation_probability must be in [0, 1]"),
            (0.0 <= self.dagger_lifelong <= 1.0, "dagger_lifelong must be in [0, 1]"),
            (
                self.rl_shield_patience is None or self.rl_shield_patience >= 0,
                "rl_shield_patience must be at least 0",
            ),
            (0.0 <= self.rl_lifelong <= 1.0, "rl_lifelong must be in [0, 1]"),
            (0.0 < self.gamma <= 1.0, "gamma must be in (0, 1]"),
            (self.update_every >= 1 and self.episode_length >= 1, "update_every and episode_length must be positive"),
            (len(self.sizes) == len(self.size_weights), "sizes and size_weights must have the same length"),
            (self.learning_rate > 0, "learning_rate must be positive"),
            (
                isinstance(self.num_agents, int)
                and self.num_agents >= 1
                or isinstance(self.num_agents, list)
                and len(self.num_agents) == 2
                and 1 <= self.num_agents[0] <= self.num_agents[1],
                "num_agents must be a positive number or a [min, max] range",
            ),
            (self.team_share_max is None or 0 < self.team_share_max <= 1, "team_share_max must be in (0, 1]"),
            (self.rl_update_agents >= 0, "rl_update_agents must be 0 (all) or a positive number"),
            (
                set(self.map_kinds) <= set(MAP_KINDS) and len(self.map_kinds) >= 1,
                f"map_kinds must be a non-empty list of {list(MAP_KINDS)}, got {self.map_kinds}",
            ),
            (
                all(_eval_cell_ok(c) for c in self.eval_cells),
                "eval_cells must be [side, density, agents] or [kind, side, agents] "
                f"with a kind of {list(MAP_KINDS)}, got {self.eval_cells}",
            ),
            (
                len(self.map_kinds) == len(self.map_kind_weights)
                and all(w >= 0 for w in self.map_kind_weights)
                and sum(self.map_kind_weights) > 0,
                "map_kind_weights must be one non-negative weight per map kind, not all 0",
            ),
        ]
        for ok, message in checks:
            if not ok:
                raise InputError(where, message)

    def to_dict(self) -> dict:
        d = asdict(self)
        d["net"] = self.net.to_dict()
        return d

    def dump(self, path: str | os.PathLike) -> None:
        with open(path, "w", encoding="utf-8") as f:
            yaml.safe_dump(self.to_dict(), f, sort_keys=False)

    def fingerprint(self) -> str:
        """The settings that define the experiment; a run resumes only under the same fingerprint."""
        return json.dumps({k: v for k, v in self.to_dict().items() if k not in RESUMABLE_CHANGES}, sort_keys=True)


EXPERTS = ("odrm", "lacam", "lns")


def _eval_cell_ok(cell) -> bool:
    if not isinstance(cell, (list, tuple)) or len(cell) != 3:
        return False
    number = lambda v: isinstance(v, (int, float)) and not isinstance(v, bool)  # noqa: E731
    if isinstance(cell[0], str):
        return cell[0] in MAP_KINDS and all(number(v) and v >= 1 for v in cell[1:])
    return all(number(v) for v in cell) and cell[0] >= 1 and 0 <= cell[1] < 1 and cell[2] >= 1


# Fields a resumed run may change (recorded in config-history.yaml): schedule and
# bookkeeping, plus the data-collection knobs that a curriculum adjusts.
RESUMABLE_CHANGES = frozenset(
    {
        "rounds",
        "checkpoint_every",
        "keep_snapshots",
        "eval_every",
        "eval_instances",
        "eval_cells",
        "demo_workers",
        "torch_threads",
        "demo_dirs",
        "dagger_probability",
        "dagger_max_prefix",
        "dagger_lifelong",
        "imitation_probability",
        "imitation_warmup_rounds",
    }
)
