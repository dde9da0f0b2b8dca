"""Campaign specs: a base scenario, the fields to vary, and each instance's inputs.

A spec is TOML (a shipped name, `shipped_specs`, or a file)::

    name = "example"
    base = "paper"            # a shipped scenario's name or a scenario file
    seed = 7
    chunk = 250               # batch instances per task
    expect = ["phi_abs_max < 2e-4"]   # added to the scenario's checks
    [run]
    backend = "numpy"         # the batch path's: numpy or c (the same results)
    lockstep = "sil"          # the lock-step parts': sil (the C SIL batch) or rig (the same rows)
    [set]                     # fields every instance shares
    "run.duration" = 5.0
    [[part]]                  # one or more parts; without any, the top level is one part
    name = "spread"
    count = 100               # instances per grid point (random draws, fault seeds)
    [part.grid]
    "controller.k_sw" = [0.01, 0.02]
    "plant.x0.th1_dot" = { linspace = [0.05, 0.15, 3] }
    [part.random]
    "plant.b_eq" = { uniform = [0.8, 1.2], relative = true }

Fields are the base scenario's ``SECTION.KEY`` names (`rig.campaign.base`). Instance
``i``'s inputs depend only on the spec and ``i``: its grid point is ``i``'s
mixed-radix digits, its random draws come from ``SeedSequence([seed, i])``, and
so does its fault seed (``run.seed``). So any worker count, chunking or resume
gives the same instances.
"""

__all__ = [
    "LOCKSTEP_BACKENDS",
    "Dimension",
    "Part",
    "Spec",
    "SpecError",
    "instance_inputs",
    "load_spec",
    "parse_spec",
    "shipped_specs",
    "spec_path",
]

import hashlib
import math
import tomllib
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from rig.campaign.base import FAULT_NUMBERS, base_fields, base_targets, check_field, run_config
from rig.campaign.verdict_columns import check_expect
from rig.hil.scenario_file import ScenarioError
from rig.hil.settings import ConfigError
from rig.offline.batch import BACKENDS

# Fields only the lock-step rig has: varying one (or any faults) takes a part there.
RIG_ONLY = ("faults.", "supervisor.", "bus.")
PATHS = ("auto", "batch", "lockstep")
# What runs a lock-step part: the SIL batch (`rig.offline.sil_batch`, the whole rig in C,
# bit-identical) or the rig itself (`rig.hil.roles.run_plant_role`, to cross-check).
LOCKSTEP_BACKENDS = ("sil", "rig")
DISTS = ("uniform", "normal", "loguniform")
_TOP_KEYS = {"name", "description", "base", "seed", "chunk", "set", "expect", "part", "run"}
_PART_KEYS = {"name", "count", "grid", "random", "expect", "path"}
DEFAULT_CHUNK = 250
MAX_INSTANCES = 10_000_000


class SpecError(ValueError):
    """A spec that cannot run: one line naming the file, the key and the fix."""


@dataclass(frozen=True)
class Dimension:
    """One varied field: grid ``values``, or a random draw ``dist(a, b)``."""

    field: str
    values: tuple[Any, ...] = ()
    dist: str = ""
    a: float = 0.0
    b: float = 0.0
    relative: bool = False  # a draw multiplies the base value

    def draw(self, rng: np.random.Generator, base: float) -> float:
        if self.dist == "uniform":
            v = float(rng.uniform(self.a, self.b))
        elif self.dist == "normal":
            v = float(rng.normal(self.a, self.b))
        else:
            v = math.exp(float(rng.uniform(math.log(self.a), math.log(self.b))))
        return base * v if self.relative else v


@dataclass(frozen=True)
class Part:
    """Instances ``offset .. offset + size``: the grid's product times ``count`` draws."""

    name: str
    offset: int
    grid: tuple[Dimension, ...]
    random: tuple[Dimension, ...]
    count: int
    expect: tuple[str, ...]
    path: str  # "batch" or "lockstep"

    @property
    def size(self) -> int:
        return math.prod(len(d.values) for d in self.grid) * self.count

    @property
    def varied(self) -> tuple[str, ...]:
        return tuple(d.field for d in (*self.grid, *self.random))


@dataclass(frozen=True)
class Spec:
    name: str
    source: str  # the file it came from, for messages
    text: str  # the TOML as given: the manifest's record and the resume check
    seed: int
    chunk: int
    base: dict[str, Any]
    parts: tuple[Part, ...]
    expect: tuple[str, ...] = ()
    description: str = ""
    base_name: str = "paper"
    set_fields: dict[str, Any] = field(default_factory=dict)
    base_source: str = ""  # the scenario file the base came from
    base_targets: dict[str, Any] = field(default_factory=dict)  # its scenario targets
    backend: str = "numpy"  # the batch path's (rig.offline.batch.BACKENDS): same results
    lockstep: str = "sil"  # the lock-step parts' (LOCKSTEP_BACKENDS): same results

    @property
    def instances(self) -> int:
        return sum(p.size for p in self.parts)

    @property
    def varied(self) -> tuple[str, ...]:
        """Every field some part varies (plus the fault seed of lock-step parts), in order."""
        names: list[str] = []
        for p in self.parts:
            extra = ("run.seed",) if p.path == "lockstep" else ()
            names += [f for f in (*p.varied, *extra) if f not in names]
        return tuple(names)

    @property
    def digest(self) -> str:
        return hashlib.sha256(self.text.encode()).hexdigest()[:16]

    def part_of(self, index: int) -> Part:
        for p in self.parts:
            if p.offset <= index < p.offset + p.size:
                return p
        raise IndexError(f"instance {index}: the spec has {self.instances}")


def shipped_specs() -> list[str]:
    """The names of the specs shipped with the package (``rig/campaign/specs/NAME.toml``)."""
    d = resources.files("rig.campaign") / "specs"
    return sorted(p.name.removesuffix(".toml") for p in d.iterdir() if p.name.endswith(".toml"))


def spec_path(name: str) -> Path:
    """A file given as such, or a shipped spec's file."""
    p = Path(name)
    if p.suffix == ".toml" or p.exists():
        return p
    if name not in shipped_specs():
        raise SpecError(
            f"spec {name!r}: neither a file nor a shipped spec; give a .toml file or one of "
            f"{', '.join(shipped_specs())} (python -m rig.campaign --list)"
        )
    return Path(str(resources.files("rig.campaign") / "specs" / f"{name}.toml"))


def load_spec(name: str) -> Spec:
    path = spec_path(name)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as e:
        raise SpecError(f"spec {path}: cannot read it ({e.strerror})") from None
    return parse_spec(text, str(path))


_XCP_SETTINGS = ("calibrate.schedule", "daq.measure")  # the lock-step rig's XCP master's


def load_base(name: str, source: str) -> tuple[str, dict[str, Any], dict[str, Any]]:
    """The scenario a spec's ``base`` names (a shipped name or a file): its file, its
    targets and its fields (`rig.campaign.base`)."""
    try:
        path, targets = base_targets(name)
        fields = base_fields(path, targets)
    except (ScenarioError, ConfigError, ValueError) as e:
        raise SpecError(f"{source}: base = {name!r}: {e}") from None
    xcp = [k for k in _XCP_SETTINGS if targets.get(k)]
    if xcp:
        # the batch backends have no XCP master: running the base without its gain
        # changes or DAQ list would judge another run than the scenario's
        raise SpecError(
            f"{source}: base = {name!r} sets {', '.join(xcp)}, which a campaign cannot run "
            "(no XCP master in its backends): use a base without [[calibrate]] and [daq], "
            "or run it with rig.run --mode lockstep"
        )
    return path, targets, fields


def parse_spec(text: str, source: str = "<spec>") -> Spec:
    try:
        doc = tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise SpecError(f"{source}: not TOML ({e})") from None
    _check_keys(doc, _TOP_KEYS, source, "top level")
    base_name = _typed(doc, "base", str, "paper", source)
    base_source, targets, base = load_base(base_name, source)
    set_fields = {
        _field(k, base, source): v for k, v in _typed(doc, "set", dict, {}, source).items()
    }
    for k, v in set_fields.items():
        base[k] = _check_value(k, v, base[k], source, "set")
    _check_settings(base_source, targets, base, source, "[set]")
    seed = _typed(doc, "seed", int, 0, source)
    chunk = _typed(doc, "chunk", int, DEFAULT_CHUNK, source)
    if seed < 0 or chunk < 1:
        raise SpecError(f"{source}: seed must be >= 0 and chunk >= 1 (seed {seed}, chunk {chunk})")
    expect = tuple(_typed(doc, "expect", list, [], source))
    parts_doc = _typed(doc, "part", list, [], source)
    if not parts_doc:
        parts_doc = [{k: doc[k] for k in _PART_KEYS - {"expect", "name"} if k in doc}]
    parts = _parts(parts_doc, base, source)
    for p in parts:  # each grid value is checked as a scenario's would be (draws: as they run)
        for d in p.grid:
            for v in d.values:
                _check_settings(base_source, targets, {**base, d.field: v}, source, "grid")
    for path in {p.path for p in parts}:  # each part judges the spec's expectations
        _check_expect(expect, source, path)
    spec = Spec(
        name=_typed(doc, "name", str, Path(source).stem, source),
        source=source,
        text=text,
        seed=seed,
        chunk=chunk,
        base=base,
        parts=parts,
        expect=expect,
        description=_typed(doc, "description", str, "", source),
        base_name=base_name,
        set_fields=set_fields,
        base_source=base_source,
        base_targets=targets,
        **_backends(_typed(doc, "run", dict, {}, source), source),
    )
    if not 0 < spec.instances <= MAX_INSTANCES:
        raise SpecError(f"{source}: {spec.instances} instances; must be 1..{MAX_INSTANCES}")
    return spec


def _check_settings(
    base_source: str, targets: dict[str, Any], inputs: dict[str, Any], source: str, where: str
) -> None:
    """Refuse a value its setting refuses, with the setting's own line."""
    try:
        run_config(base_source, targets, inputs, (), bus=False)
    except (ConfigError, ValueError) as e:
        raise SpecError(f"{source}: {where} {e}") from None


def _backends(run: dict[str, Any], source: str) -> dict[str, str]:
    """The spec's ``[run] backend`` (numpy or c) and ``[run] lockstep`` (sil or rig)."""
    _check_keys(run, {"backend", "lockstep"}, source, "[run]")
    out = {}
    for key, default, allowed in (
        ("backend", "numpy", BACKENDS),
        ("lockstep", "sil", LOCKSTEP_BACKENDS),
    ):
        v = _typed(run, key, str, default, source)
        if v not in allowed:
            raise SpecError(f"{source}: [run] {key} = {v!r}: use one of {', '.join(allowed)}")
        out[key] = str(v)
    return out


def _check_expect(expect: tuple[Any, ...], source: str, path: str) -> None:
    for e in expect:
        try:
            check_expect(e, path)
        except ValueError as err:
            raise SpecError(f"{source}: {err}") from None


def _check_keys(d: dict[str, Any], allowed: set[str], source: str, where: str) -> None:
    for k in d:
        if k not in allowed and not (where == "top level" and k in _PART_KEYS):
            raise SpecError(
                f"{source}: {where}: unknown key {k!r}; use {', '.join(sorted(allowed))}"
            )


def _typed(d: dict[str, Any], key: str, kind: type, default: Any, source: str) -> Any:
    v = d.get(key, default)
    if not isinstance(v, kind) or (kind is int and isinstance(v, bool)):
        raise SpecError(f"{source}: {key} = {v!r}: must be a {kind.__name__}")
    return v


def _field(name: str, base: dict[str, Any], source: str) -> str:
    why = check_field(name, base)
    if why is not None:
        raise SpecError(f"{source}: {why} (docs/campaigns.md)")
    return name


def _check_value(name: str, v: Any, base: Any, source: str, where: str) -> Any:
    """``v`` as the field's type (an int where a float goes is that float)."""
    if isinstance(base, bool) or isinstance(v, bool):
        ok = isinstance(v, bool) and isinstance(base, bool)
    elif isinstance(base, float):
        ok = isinstance(v, int | float)
        v = float(v) if ok else v
    else:
        ok = type(v) is type(base)
    if not ok:
        raise SpecError(
            f"{source}: {where} {name!r} = {v!r}: must be a {type(base).__name__} like {base!r}"
        )
    return v


def _parts(docs: list[Any], base: dict[str, Any], source: str) -> tuple[Part, ...]:
    parts: list[Part] = []
    offset = 0
    for i, d in enumerate(docs):
        if not isinstance(d, dict):
            raise SpecError(f"{source}: part {i + 1}: must be a table ([[part]])")
        p = _part(d, base, source, offset, i)
        parts.append(p)
        offset += p.size
    if len({p.name for p in parts}) != len(parts):
        raise SpecError(f"{source}: two parts share a name; give each part its own name")
    return tuple(parts)


def _part(d: dict[str, Any], base: dict[str, Any], source: str, offset: int, i: int) -> Part:
    name = _typed(d, "name", str, f"part{i + 1}" if i else "main", source)
    where = f"part {name!r}"
    _check_keys(d, _PART_KEYS, source, where)
    grid = tuple(
        _grid_dim(_field(k, base, source), v, base, source)
        for k, v in _typed(d, "grid", dict, {}, source).items()
    )
    rand = tuple(
        _random_dim(_field(k, base, source), v, base, source)
        for k, v in _typed(d, "random", dict, {}, source).items()
    )
    count = _typed(d, "count", int, 1, source)
    if count < 1:  # without [random], lock-step repeats differ in their fault seeds
        raise SpecError(f"{source}: {where}: count {count}: must be >= 1")
    fields = [x.field for x in (*grid, *rand)]
    if len(set(fields)) != len(fields):
        raise SpecError(f"{source}: {where}: a field is varied twice")
    expect = tuple(_typed(d, "expect", list, [], source))
    path = _path(_typed(d, "path", str, "auto", source), fields, base, source, where)
    _check_expect(expect, source, path)
    return Part(name, offset, grid, rand, count, expect, path)


def _path(path: str, fields: list[str], base: dict[str, Any], source: str, where: str) -> str:
    if path not in PATHS:
        raise SpecError(f"{source}: {where}: path {path!r}: use one of {', '.join(PATHS)}")
    rig = [f for f in fields if f.startswith(RIG_ONLY)]
    faulty = bool(base["faults.spec"]) or any(base[f"faults.{k}"] for k in FAULT_NUMBERS)
    if path == "auto":
        return "lockstep" if rig or faulty else "batch"
    if path == "batch" and (rig or faulty):
        what = rig[0] if rig else "faults"
        raise SpecError(
            f'{source}: {where}: path = "batch" has no bus or supervisor, but {what} is '
            'set or varied; use path = "lockstep" (or "auto")'
        )
    if "run.duration" in fields:
        raise SpecError(f"{source}: {where}: run.duration cannot vary; set it in [set]")
    return path


def _grid_dim(name: str, v: Any, base: dict[str, Any], source: str) -> Dimension:
    if isinstance(v, dict) and set(v) == {"linspace"}:
        lo_hi_n = v["linspace"]
        if not (isinstance(lo_hi_n, list) and len(lo_hi_n) == 3 and isinstance(lo_hi_n[2], int)):
            raise SpecError(f"{source}: grid {name!r}: linspace = [LOW, HIGH, COUNT]")
        if not isinstance(base[name], float) or lo_hi_n[2] < 1:
            raise SpecError(f"{source}: grid {name!r}: linspace needs a float field, COUNT >= 1")
        values = tuple(float(x) for x in np.linspace(lo_hi_n[0], lo_hi_n[1], lo_hi_n[2]))
    elif isinstance(v, list) and v:
        values = tuple(_check_value(name, x, base[name], source, "grid") for x in v)
    else:
        raise SpecError(
            f"{source}: grid {name!r} = {v!r}: give a non-empty list of values or "
            "{ linspace = [LOW, HIGH, COUNT] }"
        )
    return Dimension(name, values=values)


def _random_dim(name: str, v: Any, base: dict[str, Any], source: str) -> Dimension:
    where = f"{source}: random {name!r}"
    if not isinstance(base[name], float) or isinstance(base[name], bool):
        raise SpecError(f"{where}: only float fields are drawn; give a grid for it")
    if not isinstance(v, dict):
        raise SpecError(f"{where}: give {{ uniform = [LOW, HIGH] }} (or normal, loguniform)")
    dists = [k for k in v if k in DISTS]
    extra = set(v) - set(DISTS) - {"relative"}
    if len(dists) != 1 or extra:
        raise SpecError(f"{where}: one of {', '.join(DISTS)} = [A, B], and relative = true/false")
    dist = dists[0]
    ab = v[dist]
    ok = isinstance(ab, list) and len(ab) == 2 and all(isinstance(x, int | float) for x in ab)
    if not ok or (dist == "loguniform" and min(ab) <= 0) or (dist == "normal" and ab[1] < 0):
        raise SpecError(f"{where}: {dist} = [A, B] of numbers (loguniform: > 0, normal: std >= 0)")
    relative = v.get("relative", False)
    if not isinstance(relative, bool):
        raise SpecError(f"{where}: relative = true or false")
    return Dimension(name, dist=dist, a=float(ab[0]), b=float(ab[1]), relative=relative)


def _grid_point(part: Part, local: int) -> dict[str, Any]:
    point: dict[str, Any] = {}
    for d in reversed(part.grid):  # the last grid field varies fastest
        local, k = divmod(local, len(d.values))
        point[d.field] = d.values[k]
    return point


def instance_inputs(spec: Spec, index: int) -> dict[str, Any]:
    """Every field of instance ``index``: the base, its grid point and its draws."""
    part = spec.part_of(index)
    ss = np.random.SeedSequence([spec.seed, index])
    rng = np.random.default_rng(ss)
    inputs = dict(spec.base)
    inputs.update(_grid_point(part, (index - part.offset) // part.count))
    for d in part.random:
        inputs[d.field] = d.draw(rng, spec.base[d.field])
    fixed = "run.seed" in spec.set_fields or "run.seed" in part.varied
    if part.path == "lockstep" and not fixed:  # the faults' seed (rig.run --seed)
        inputs["run.seed"] = int(ss.generate_state(1)[0] % 2**31)
    return inputs
