"""Behaviour policies as small files: a SAC actor's weights in safetensors, with its record.

A behaviour-matched source needs the target's behaviour policy. Training it is an hour of SAC
per env on a laptop, and a SAC run repeated on another CPU is another run (floating point
parts after some thousand updates), so the policy itself is what makes a suite reproducible.
A policy file holds the actor of one SAC checkpoint (`NumpyActor`'s arrays, float32) and, as
safetensors metadata, the record of where it came from: the env, the SAC run and settings, the
checkpoint and its evaluation, the dataset it was exported from (with its content hash), the
versions and the machine. Nothing in it is code; reading it runs nothing.

The files the project ships live in `dynshift/policies/` and are named by their stem
(``--policy-file hopper-medium``); any other path works the same. What stays machine-dependent
is the rollout: MuJoCo and NumPy float results may differ in the last bits between builds and
CPUs, so a suite redrawn elsewhere is the same distribution, not the same bytes (each dataset
records the content hash of what it drew).
"""

from __future__ import annotations

import hashlib
import json
import math
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from dynshift.core.documents import parse_json
from dynshift.core.errors import DynshiftError
from dynshift.core.files import atomic_file, check_path_fits, clipped, read_bounded
from dynshift.data.sac import NumpyActor

RECORD_KEY = "dynshift_policy"
MAX_POLICY_BYTES = 64 * 2**20  # a 256x256 actor takes 0.3 MB; the largest allowed net fits
FORMAT = 1


@dataclass(frozen=True)
class PolicyFile:
    """A behaviour policy read from a file.

    Attributes:
        actor: The SAC actor, evaluated in NumPy.
        record: Where it came from (module doc); ``record["env"]`` is the env it acts in.
        path: The file it was read from.
        sha256: The file's content hash, recorded by every dataset drawn with it.
    """

    actor: NumpyActor
    record: dict[str, Any]
    path: Path
    sha256: str

    def provenance(self) -> dict[str, Any]:
        return {"policy_file": self.path.name, "policy_sha256": self.sha256, **self.record}


def shipped_policies() -> dict[str, Path]:
    """The policy files that ship with dynshift, by name."""
    folder = Path(str(resources.files("dynshift") / "policies"))
    return {p.stem: p for p in sorted(folder.glob("*.safetensors"))}


def resolve_policy(name_or_path: str) -> Path:
    """A shipped policy's name or a file path -> the file (a one-line error otherwise)."""
    shipped = shipped_policies()
    if name_or_path in shipped:
        return shipped[name_or_path]
    path = Path(name_or_path)
    if path.is_file():
        return path
    names = ", ".join(shipped) or "none"
    raise DynshiftError(
        f"--policy-file {name_or_path}: no such file or shipped policy (shipped: {names})"
    )


def actor_arrays(actor: NumpyActor) -> dict[str, np.ndarray]:
    """The actor's arrays by name, float32 and contiguous (safetensors' layout)."""
    arrays: dict[str, np.ndarray] = {}
    for i, (w, b) in enumerate(actor.layers):
        arrays[f"layer{i}.weight"], arrays[f"layer{i}.bias"] = w, b
    arrays["mu.weight"], arrays["mu.bias"] = actor.mu
    arrays["log_std.weight"], arrays["log_std.bias"] = actor.log_std
    arrays["action_low"], arrays["action_high"] = actor.low, actor.high
    return {k: np.ascontiguousarray(v, dtype=np.float32) for k, v in arrays.items()}


def write_policy(path: Path, actor: NumpyActor, record: dict[str, Any]) -> str:
    """Writes the file atomically; returns its sha256."""
    from safetensors.numpy import save

    metadata = {RECORD_KEY: json.dumps({"format": FORMAT, **record}, sort_keys=True)}
    blob = save(actor_arrays(actor), metadata=metadata)

    def write(tmp: Path) -> None:
        tmp.write_bytes(blob)

    atomic_file(Path(path), write)
    return hashlib.sha256(blob).hexdigest()


def read_policy(name_or_path: str) -> PolicyFile:
    """A policy file (or a shipped policy's name), checked for the arrays an actor needs."""
    from safetensors import SafetensorError
    from safetensors.numpy import load

    path = resolve_policy(name_or_path)
    blob = read_bounded(path, MAX_POLICY_BYTES, "--policy-file")
    where = f"--policy-file {path}"
    try:
        arrays = load(blob)
        text = _metadata(blob).get(RECORD_KEY, "null")
    except (SafetensorError, ValueError) as exc:
        raise DynshiftError(f"{where}: not a dynshift policy file ({exc})") from None
    record = parse_json(str(text).encode(), f"{where}'s record")
    if not isinstance(record, dict) or record.get("format") != FORMAT:
        raise DynshiftError(f"{where}: not a dynshift policy file (no record)")
    _check_record(record, where)
    return PolicyFile(_actor(arrays, where), record, path, hashlib.sha256(blob).hexdigest())


def _metadata(blob: bytes) -> dict[str, str]:
    """The safetensors header's ``__metadata__`` (the format: 8-byte length, then JSON)."""
    size = int.from_bytes(blob[:8], "little")
    return json.loads(blob[8 : 8 + size]).get("__metadata__", {}) or {}


def _check_record(record: dict[str, Any], where: str) -> None:
    """Refuses a record without what collect and the reports read from it."""
    from dynshift.envs.base import BASE_ENVS

    for key in ("env", "quality", "sac_run"):
        if not isinstance(record.get(key), str):
            raise DynshiftError(f"{where}: its record has no {key} (text)")
    if record["env"] not in BASE_ENVS:
        raise DynshiftError(
            f"{where}: its record names env {record['env']!r}; valid: {', '.join(BASE_ENVS)}"
        )
    for key in ("checkpoint", "expert_checkpoint"):
        value = record.get(key)
        if value is not None and not (
            isinstance(value, dict) and _finite_number(value.get("return"))
        ):
            raise DynshiftError(f"{where}: its record's {key} has no finite return")


def _finite_number(value: object) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool) and math.isfinite(value)


def _actor(arrays: dict[str, np.ndarray], where: str) -> NumpyActor:
    """The actor of a file's arrays (`_check_arrays` says what is refused)."""
    layers: list[tuple[np.ndarray, np.ndarray]] = []
    while f"layer{len(layers)}.weight" in arrays:
        i = len(layers)
        layers.append((arrays[f"layer{i}.weight"], arrays.get(f"layer{i}.bias", np.empty(0))))
    needed = ("mu.weight", "mu.bias", "log_std.weight", "log_std.bias", "action_low")
    missing = [k for k in (*needed, "action_high") if k not in arrays]
    if not layers or missing:
        raise DynshiftError(f"{where}: missing arrays {', '.join(missing)}")
    _check_arrays(arrays, layers, where)
    return NumpyActor(
        tuple(layers),
        (arrays["mu.weight"], arrays["mu.bias"]),
        (arrays["log_std.weight"], arrays["log_std.bias"]),
        arrays["action_low"].astype(np.float64),
        arrays["action_high"].astype(np.float64),
    )


def _check_arrays(
    arrays: dict[str, np.ndarray], layers: list[tuple[np.ndarray, np.ndarray]], where: str
) -> None:
    """Refuses arrays that are not finite floats, do not chain into one MLP (weights are
    (in, out)), or bound the actions by anything but intervals low < high."""
    for name, array in arrays.items():
        if array.dtype.kind != "f" or not np.isfinite(array).all():
            raise DynshiftError(
                f"{where}: {name} holds {array.dtype} values that are not all finite floats"
            )
    width = layers[0][0].shape[0] if layers[0][0].ndim == 2 else -1
    for name, (w, b) in [
        *((f"layer{i}", wb) for i, wb in enumerate(layers)),
        ("mu", (arrays["mu.weight"], arrays["mu.bias"])),
        ("log_std", (arrays["log_std.weight"], arrays["log_std.bias"])),
    ]:
        if w.ndim != 2 or w.shape[0] != width or b.shape != (w.shape[1],):
            raise DynshiftError(
                f"{where}: {name}'s weight {w.shape} and bias {b.shape} do not follow "
                f"a layer of width {width}"
            )
        if name.startswith("layer"):
            width = w.shape[1]
    low, high = arrays["action_low"].astype(np.float64), arrays["action_high"].astype(np.float64)
    acts = arrays["mu.weight"].shape[1]
    if (
        arrays["log_std.weight"].shape[1] != acts
        or low.shape != (acts,)
        or high.shape != (acts,)
        or not (low < high).all()
    ):
        raise DynshiftError(f"{where}: its action bounds are not {acts} intervals low < high")


POLICY_QUALITIES = ("medium", "expert")


def export_policy(dataset_id: str, workdir: Path, out: Path, quality: str = "medium") -> str:
    """Writes a checkpoint policy of the SAC run that recorded `dataset_id` to `out`.

    `quality` picks the checkpoint: the dataset's medium one, or the run's final (expert) one.

    Returns the file's sha256. The record names the run, its settings and the checkpoint's
    evaluation, so a stranger can tell what policy they roll out without the run itself.
    """
    from dynshift.core.provenance import machine, source_revision
    from dynshift.data.behaviour import behaviour_run
    from dynshift.data.minari_io import load, provenance, versions

    check_path_fits(Path(out), f"cannot write {clipped(str(out))}")
    if quality not in POLICY_QUALITIES:
        raise DynshiftError(f"unknown quality {quality!r}; valid: {', '.join(POLICY_QUALITIES)}")
    prov = provenance(load(dataset_id))
    made_by = prov.get("collect_config") or {}  # behaviour_run refuses a dataset without one
    env, shift = made_by.get("env", ""), made_by.get("shift", "")
    found = behaviour_run(dataset_id, Path(workdir), env, shift, "cpu")
    checkpoint = prov[f"{quality}_checkpoint"]
    record = {
        "env": env,
        "shift": shift,
        "quality": quality,
        "checkpoint": checkpoint,
        "medium_rule": prov.get("medium_rule"),
        "expert_checkpoint": prov.get("expert_checkpoint"),
        "sac_run": found.run.folder.name,
        "sac": prov["collect_config"]["sac"],
        "seed": prov["seed"],
        "exported_from": {
            "dataset_id": dataset_id,
            "content_sha256": prov.get("content_sha256"),
        },
        "trained_with": {"versions": prov.get("versions"), "machine": prov.get("machine")},
        "exported_with": {
            "versions": versions(),
            "machine": machine(),
            "dynshift_revision": source_revision(),
        },
    }
    return write_policy(Path(out), found.run.load_policy(int(checkpoint["step"])), record)


def check_acts_in(policy: PolicyFile, obs_dim: int, act_dim: int, env: str) -> None:
    """Refuses a policy whose input or output size is not the env's."""
    mine = (policy.actor.layers[0][0].shape[0], policy.actor.mu[0].shape[1])
    if mine != (obs_dim, act_dim):
        raise DynshiftError(
            f"--policy-file {policy.path}: its policy maps {mine[0]} observations to "
            f"{mine[1]} actions; {env} has {obs_dim} and {act_dim}"
        )
