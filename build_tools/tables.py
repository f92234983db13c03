"""Load and check the per-model variable tables (fmu_src/<model>/variables.toml).

The table is the single source of truth for a model's interface: value references are
assigned here (time = 0, then table order), and the C header, modelDescription.xml and the
README tables are all generated from the resulting :class:`ModelTable`.

``[model] sources`` lists the model's C files as paths relative to ``fmu_src/``, in build
order, e.g. ``["blocks/tmd_physics.c", "blocks/ratio_input.c", "tmd_cvt/model.c"]``: the
shared physics blocks live in ``fmu_src/blocks/``, each model folder holds its
``variables.toml`` and ``model.c``. The header next to a listed ``.c`` goes with it. Inside
the FMU the sources are stored flat (``sources/<name>``), so the file names must be unique.
``[model] time_events = true``: the model has time events in Model Exchange (its model.c
implements ``model_time_event``, see fmu_common.h).

Array parameters. A ``[[variables]]`` entry with ``size = N`` is an array: the loader expands
it into N scalar FMI variables ``<name>_<i>`` (i zero-padded to the digits of N - 1, so
``ratio_table_speed_00`` ... ``_31``, ``ctl_period_0`` ... ``_7``), each with the entry's
attributes and its ``description`` formatted with ``{i}`` (e.g. ``"node {i}"``,
``"ratio_table_speed_{i:02d}"``). Consecutive entries with the same ``interleave`` name and
size are expanded element by element (``speed_00, ratio_00, speed_01, ...``): a table of
records. The generated C exposes an array as one member of ModelVariables
(``double ratio_table_speed[32]``, length ``LEN_ratio_table_speed``); the value reference of
each element is still assigned here in table order, so the C never depends on it.

An array's ``start`` is a list (one value counts as a list of one), or ``start_data =
{file = "<json>", key = "<entry>"}``: the list under that key of a JSON file in the model
folder. A list of n < ``size`` values is continued linearly, element i = last +
(i - n + 1) * ``pad_step`` (default 0: the last value repeated). ``start_data = {file = ...,
len = "<entry>"}`` gives a scalar the length of such a list.

The CVTController's speed -> ratio table comes from a sweep (``python -m
pyfmu_wrapper.apps.controller_table``) and its numbers are stored once, in the generated
``fmu_src/cvt_controller/ratio_table.json`` that the table entries name with ``start_data``,
not inline in variables.toml, because: the generator then writes one file of its own and
never edits the hand-written table (no generated block inside it); the amplitudes and grids
of the sweep stay next to the nodes they belong to, in the one file the readers of the sweep
result (the run-up's steady envelope, the controller tests) already read; and the table
entries stay two short array declarations.
"""

from __future__ import annotations

import hashlib
import json
import re
import tomllib
import uuid
from dataclasses import dataclass, field
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
FMU_SRC = ROOT / "fmu_src"
COMMON = FMU_SRC / "common"

TYPES = ("Real", "Integer", "Boolean")
CAUSALITIES = ("parameter", "calculatedParameter", "input", "output", "local", "independent")
VARIABILITIES = ("constant", "fixed", "tunable", "discrete", "continuous")


class TableError(ValueError):
    """A variable table is inconsistent; the message names the file and the variable."""


@dataclass
class Variable:
    name: str
    type: str
    causality: str
    variability: str
    description: str = ""
    unit: str | None = None
    start: float | int | bool | None = None
    initial: str | None = None
    min: float | None = None
    max: float | None = None
    state: bool = False
    nominal: float | None = None   # Real only; states: sets the importer's absolute tolerance
    derivative_of: str | None = None
    dependencies: list[str] | None = None
    vr: int = -1
    array: str | None = None   # set by the loader for the elements of an array entry
    element: int = -1

    @property
    def member(self) -> str:
        """The variable in the generated ModelVariables struct (an array element or a
        scalar member)."""
        return f"{self.array}[{self.element}]" if self.array else self.cname

    @property
    def cname(self) -> str:
        return re.sub(r"[^A-Za-z0-9_]", "_", self.name.replace("der(", "der_").rstrip(")"))

    @property
    def index(self) -> int:
        """1-based position in ModelVariables."""
        return self.vr + 1

    @property
    def settable_before_init(self) -> bool:
        return self.causality in ("input", "parameter") or self.initial in ("exact", "approx")


@dataclass
class ModelTable:
    identifier: str
    description: str
    directory: Path
    sources: list[str]
    variables: list[Variable] = field(default_factory=list)
    time_events: bool = False   # [model] time_events: model.c implements model_time_event

    @property
    def source_paths(self) -> list[Path]:
        """The listed C sources as paths (checked to exist by :func:`load`)."""
        return [FMU_SRC / s for s in self.sources]

    def by_name(self, name: str) -> Variable:
        for v in self.variables:
            if v.name == name:
                return v
        raise KeyError(name)

    @property
    def states(self) -> list[Variable]:
        return [v for v in self.variables if v.state]

    @property
    def derivatives(self) -> list[Variable]:
        # ordered like the states
        ders = {v.derivative_of: v for v in self.variables if v.derivative_of}
        return [ders[s.name] for s in self.states]

    @property
    def real_inputs(self) -> list[Variable]:
        return [v for v in self.variables if v.causality == "input" and v.type == "Real"]

    @property
    def outputs(self) -> list[Variable]:
        return [v for v in self.variables if v.causality == "output"]

    @property
    def jac_rows(self) -> list[Variable]:
        return self.derivatives + [v for v in self.outputs if v.type == "Real"]

    @property
    def jac_cols(self) -> list[Variable]:
        return self.states + self.real_inputs

    @property
    def guid(self) -> str:
        """Deterministic: a UUID5 of the interface, so rebuilding gives the same FMU."""
        text = repr([(v.name, v.type, v.causality, v.variability, v.start, v.vr)
                     for v in self.variables])
        digest = hashlib.sha1(text.encode()).hexdigest()
        return "{" + str(uuid.uuid5(uuid.NAMESPACE_URL, self.identifier + digest)) + "}"


def _variable(raw: dict, where: str) -> Variable:
    known = set(Variable.__dataclass_fields__) - {"vr", "array", "element"}
    extra = set(raw) - known
    if extra:
        raise TableError(f"{where}: unknown key(s) {sorted(extra)}")
    try:
        v = Variable(**raw)
    except TypeError as exc:
        raise TableError(f"{where}: {exc}") from None
    if v.type not in TYPES:
        raise TableError(f"{where}: type {v.type!r} not one of {TYPES}")
    if v.causality not in CAUSALITIES:
        raise TableError(f"{where}: causality {v.causality!r} not one of {CAUSALITIES}")
    if v.variability not in VARIABILITIES:
        raise TableError(f"{where}: variability {v.variability!r}")
    if v.nominal is not None and (v.type != "Real" or not v.nominal > 0):
        raise TableError(f"{where}: nominal must be a positive number of a Real variable")
    if v.causality in ("parameter", "input") and v.start is None:
        raise TableError(f"{where}: {v.causality} {v.name} needs a start value")
    return v


ARRAY_KEYS = ("size", "interleave", "pad_step")


def _start_data(spec: object, directory: Path, where: str) -> object:
    """The start value(s) named by start_data: a list of a JSON file, or its length."""
    if not (isinstance(spec, dict) and "file" in spec and len(spec) == 2 and
            ("key" in spec) != ("len" in spec)):
        raise TableError(f"{where}: start_data must be {{file = ..., key = ...}} or "
                         "{file = ..., len = ...}")
    path = directory / spec["file"]
    try:
        data = json.loads(path.read_text())
    except FileNotFoundError:
        raise TableError(f"{where}: start_data file {path} not found") from None
    entry = spec.get("key", spec.get("len"))
    if entry not in data:
        raise TableError(f"{where}: {path} has no entry {entry!r}")
    return len(data[entry]) if "len" in spec else data[entry]


def _array_starts(raw: dict, size: int, where: str) -> list | None:
    if "start" not in raw:
        return None
    values = raw["start"] if isinstance(raw["start"], list) else [raw["start"]]
    if not 1 <= len(values) <= size:
        raise TableError(f"{where}: {len(values)} start values for size {size}")
    step = raw.get("pad_step", 0)
    n = len(values)
    return values + [values[-1] + (i - n + 1) * step for i in range(n, size)]


def _elements(raw: dict, where: str) -> list[Variable]:
    size = raw["size"]
    if not isinstance(size, int) or size < 1:
        raise TableError(f"{where}: size must be a positive integer")
    if raw.get("state") or raw.get("derivative_of"):
        raise TableError(f"{where}: an array cannot be a state or a derivative")
    scalar = {k: v for k, v in raw.items() if k not in (*ARRAY_KEYS, "start")}
    starts = _array_starts(raw, size, where)
    width = len(str(size - 1))
    out = []
    for i in range(size):
        rv = {**scalar, "name": f"{raw['name']}_{i:0{width}d}",
              "description": raw.get("description", "").format(i=i)}
        if starts is not None:
            rv["start"] = starts[i]
        v = _variable(rv, f"{where} element {i}")
        v.array, v.element = raw["name"], i
        out.append(v)
    return out


def _variables(raws: list[dict], directory: Path, where: str) -> list[Variable]:
    """The scalar variables of a table's [[variables]] entries (arrays expanded)."""
    entries = []
    for i, raw in enumerate(raws):
        here = f"{where} variable #{i + 1} ({raw.get('name', '?')})"
        if "start_data" in raw:
            raw = {**{k: v for k, v in raw.items() if k != "start_data"},
                   "start": _start_data(raw["start_data"], directory, here)}
        entries.append((raw, here))
    out: list[Variable] = []
    i = 0
    while i < len(entries):
        raw, here = entries[i]
        if "size" not in raw:
            if set(raw) & set(ARRAY_KEYS):
                raise TableError(f"{here}: {sorted(set(raw) & set(ARRAY_KEYS))} need size")
            out.append(_variable(raw, here))
            i += 1
            continue
        group = [entries[i]]
        tag = raw.get("interleave")
        while tag and i + 1 < len(entries) and entries[i + 1][0].get("interleave") == tag:
            i += 1
            group.append(entries[i])
        for r, h in group[1:]:
            if r.get("size") != raw["size"]:
                raise TableError(f"{h}: interleave {tag!r} needs the size of {raw['name']}")
        elements = [_elements(r, h) for r, h in group]
        out += [v for row in zip(*elements, strict=True) for v in row]
        i += 1
    return out


def _load_raw(directory: Path) -> dict:
    path = directory / "variables.toml"
    with path.open("rb") as f:
        return tomllib.load(f)


def load(directory: Path) -> ModelTable:
    """Load fmu_src/<directory>/variables.toml, resolve includes, assign value references."""
    raw = _load_raw(directory)
    where = str(directory / "variables.toml")
    model = raw.get("model", {})
    variables = _variables(raw.get("variables", []), directory, where)
    # parameters of other models, unchanged (same names, units, defaults)
    for other in model.get("include_parameters", []):
        other_raw = _load_raw(FMU_SRC / other)
        variables += [v for v in _variables(other_raw.get("variables", []), FMU_SRC / other,
                                            str(FMU_SRC / other / "variables.toml"))
                      if v.causality == "parameter"]
    with (COMMON / "solver_variables.toml").open("rb") as f:
        for i, rv in enumerate(tomllib.load(f)["variables"]):
            variables.append(_variable(rv, f"solver_variables.toml #{i + 1}"))

    time = Variable("time", "Real", "independent", "continuous", "Simulation time", unit="s")
    table = ModelTable(
        identifier=model["identifier"],
        description=model.get("description", ""),
        directory=directory,
        sources=list(model.get("sources", [])),
        variables=[time, *variables],
        time_events=bool(model.get("time_events", False)),
    )
    for vr, v in enumerate(table.variables):
        v.vr = vr
    check_sources(table, where)
    check(table)
    return table


def check_sources(table: ModelTable, where: str) -> None:
    if not table.sources:
        raise TableError(f"{where}: [model] sources lists no C files")
    for s, path in zip(table.sources, table.source_paths, strict=True):
        if not path.is_file():
            raise TableError(f"{where}: source {s!r} not found (paths are relative to "
                             f"{FMU_SRC})")
    names = [p.name for p in table.source_paths]
    dup = {n for n in names if names.count(n) > 1}
    if dup:
        raise TableError(f"{where}: sources with the same file name {sorted(dup)} (the FMU "
                         "stores its sources flat)")


def check(table: ModelTable) -> None:
    names = [v.name for v in table.variables]
    dup = {n for n in names if names.count(n) > 1}
    if dup:
        raise TableError(f"{table.identifier}: duplicate variable names {sorted(dup)}")
    cnames = [v.cname for v in table.variables]
    arrays = {v.array for v in table.variables if v.array}
    if len(set(cnames)) != len(cnames) or arrays & set(cnames):
        raise TableError(f"{table.identifier}: variable names collide as C identifiers")
    state_names = {v.name for v in table.states}
    for v in table.variables:
        if v.state and (v.type != "Real" or v.variability != "continuous"):
            raise TableError(f"{table.identifier}: state {v.name} must be a continuous Real")
        if v.derivative_of and v.derivative_of not in state_names:
            raise TableError(f"{table.identifier}: {v.name} is the derivative of unknown "
                             f"state {v.derivative_of}")
        if v.causality == "output" and v.dependencies is None and not v.state:
            raise TableError(f"{table.identifier}: output {v.name} must declare dependencies")
        for d in v.dependencies or []:
            dv = next((w for w in table.variables if w.name == d), None)
            if dv is None or not (dv.causality in ("input", "independent") or dv.state):
                raise TableError(f"{table.identifier}: {v.name} depends on {d!r}, which is "
                                 "not an input, a state or time")
    for s in table.states:
        if s.nominal is None:
            raise TableError(f"{table.identifier}: state {s.name} must declare a nominal "
                             "(its typical magnitude: importers scale the absolute tolerance "
                             "by it)")
        if not any(v.derivative_of == s.name for v in table.variables):
            raise TableError(f"{table.identifier}: state {s.name} has no derivative variable")


def all_models() -> list[ModelTable]:
    """Every model in fmu_src/ (a folder with a variables.toml)."""
    return [load(d) for d in sorted(FMU_SRC.iterdir()) if (d / "variables.toml").exists()]
