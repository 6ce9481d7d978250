"""Model files: safetensors weights with the network and observation config as metadata.

A model file loads without running any code (no pickle).  Every way a file can
be wrong (missing, truncated, not safetensors, wrong shapes, missing config)
becomes one :class:`~primal.errors.InputError` line naming the file.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import torch
from safetensors import SafetensorError, safe_open
from safetensors.torch import load_file, save_file

from ..errors import InputError
from ..files import write_atomic
from .network import NetConfig, PrimalNet

MODEL_FILE = "primal.safetensors"
# The policy trained with the collision shield in the loop: the default of the planners that step
# through the shield (primal+shield, primal+shield+rescue, a fleet whose sim resolves by the shield).
SHIELD_MODEL_FILE = "primal-shield.safetensors"


def default_model_path(shield: bool = False) -> Path:
    """The shipped model: ``$PRIMAL_MODEL`` if set, else ``models/primal.safetensors`` of the checkout;
    with ``shield``, ``models/primal-shield.safetensors`` where the checkout has one."""
    env = os.environ.get("PRIMAL_MODEL")
    if env:
        return Path(env)
    here = Path(__file__).resolve()
    names = (SHIELD_MODEL_FILE, MODEL_FILE) if shield else (MODEL_FILE,)
    for base in here.parents:
        for name in names:
            candidate = base / "models" / name
            if candidate.is_file():
                return candidate
    # Nothing found: name the place a checkout keeps it, so the error says where to look.
    return here.parents[5] / "models" / MODEL_FILE if len(here.parents) > 5 else Path("models") / MODEL_FILE


def save_model(path: str | os.PathLike, net: PrimalNet, extra: dict | None = None) -> None:
    """Write weights plus ``{"net": config, ...extra}`` (e.g. the observation's distance cap)."""
    meta = {"format": "primal-fleet/1", "net": json.dumps(net.config.to_dict())}
    for k, v in (extra or {}).items():
        meta[k] = json.dumps(v)
    tensors = {k: v.detach().contiguous().cpu() for k, v in net.state_dict().items()}
    with write_atomic(path) as tmp:
        save_file(tensors, str(tmp), metadata=meta)


def read_metadata(path: str | os.PathLike) -> dict:
    path = os.fspath(path)
    if not os.path.isfile(path):
        raise InputError(path, "model file not found")
    try:
        with safe_open(path, framework="pt") as f:
            raw = f.metadata() or {}
    except (SafetensorError, OSError, ValueError) as e:
        raise InputError(path, f"not a readable safetensors model ({str(e).splitlines()[0]})") from None
    if raw.get("format") != "primal-fleet/1" or "net" not in raw:
        raise InputError(path, "not a primal-fleet model (metadata lacks format/net)")
    try:
        return {k: json.loads(v) for k, v in raw.items() if k != "format"}
    except json.JSONDecodeError as e:
        raise InputError(path, f"model metadata is not JSON ({e.msg})") from None


def load_model(path: str | os.PathLike | None = None, shield: bool = False) -> tuple[PrimalNet, dict]:
    """Load a model file (None: :func:`default_model_path`); returns the network (eval mode) and its metadata."""
    path = os.fspath(path if path is not None else default_model_path(shield))
    meta = read_metadata(path)
    config = NetConfig.from_dict(meta["net"])
    net = PrimalNet(config)
    try:
        state = load_file(path)
    except (SafetensorError, OSError, ValueError) as e:
        raise InputError(path, f"cannot read weights ({str(e).splitlines()[0]})") from None
    expected = net.state_dict()
    missing = sorted(set(expected) - set(state))
    unexpected = sorted(set(state) - set(expected))
    if missing or unexpected:
        raise InputError(path, f"weights do not match the config: missing {missing[:3]}, unexpected {unexpected[:3]}")
    for name, tensor in state.items():
        if tensor.shape != expected[name].shape:
            raise InputError(
                path, f"tensor {name} has shape {tuple(tensor.shape)}, config needs {tuple(expected[name].shape)}"
            )
        if not torch.isfinite(tensor).all():
            raise InputError(path, f"tensor {name} holds NaN or infinite values")
    net.load_state_dict(state)
    net.eval()
    return net, meta


def average_models(paths: list[str | os.PathLike]) -> tuple[PrimalNet, dict]:
    """The mean of several model files' weights (stochastic weight averaging, Izmailov et al. 2018).

    Snapshots of one run a few hundred rounds apart lie in one basin: their
    average decides more steadily than any one of them (``scripts/ship_model.py
    --average``; the model card has the measurement).  Returns the averaged
    network and the last file's metadata, with ``averaged_rounds`` added."""
    if not paths:
        raise InputError("average", "no model files to average")
    loaded = [(os.fspath(p), *load_model(p)) for p in paths]
    first_path, net, meta = loaded[0]
    for path, other, _ in loaded[1:]:
        if other.config != net.config:
            raise InputError(
                path, f"network {other.config.to_dict()} differs from {first_path}'s {net.config.to_dict()}"
            )
    states = [other.state_dict() for _, other, _ in loaded]
    net.load_state_dict({k: sum(s[k] for s in states) / len(states) for k in states[0]})
    meta = dict(loaded[-1][2])
    meta["averaged_rounds"] = [m.get("training", {}).get("round") for _, _, m in loaded]
    return net.eval(), meta
