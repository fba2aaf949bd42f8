"""Plant floors: is an unsafe run the controller's fault or the plant's?

A stress run is unsafe (``docs/harness.md``, *Safety keys*) when the shaft
left the trocar, a joint limit was exceeded or a tick was held.  On the
dynamic plant that can be the controller's doing or the plant's: Table I's
joint stiffness (10-120 Nm/rad) lets a 5 N force or 2 Nm of friction deflect
the tool whatever is commanded.  :func:`floor` separates the two with three
counterfactual runs of the same backend on the same scenario:

``kinematic``
    The controller in closed loop on the kinematic plant, which tracks every
    command perfectly; ``[disturbance]`` and ``[model_error]`` act through
    the dynamics and are left out (:func:`perfect_tracking`), ``[sensor]``
    stays (it is what the controller reads).  Unsafe here: the controller's
    own commands lose the trocar, break a limit or hold, on any robot.
``dynamic_replay``
    That run's commands, open loop (:func:`qpbench.sim.harness.replay`), on the
    dynamic plant with the scenario's effects: how far the plant alone takes
    a command stream that keeps the trocar.
``stiff_replay``
    The same commands on :class:`qpbench.sim.stiff_plant.StiffPlant` (5000 Nm/rad, the
    LWR4+'s stiffest joint impedance): how much of it stiffer joints recover.
``stiff_closed_loop`` (optional, ``FloorSettings.closed_loop``)
    The controller in closed loop on the stiff plant.

Why not the commands of the dynamic run itself: they hold the controller's
corrections of the plant's deflection, and replayed on a robot that does not
deflect they drive it off the trocar in the other direction (``disturbance``,
daqp-native: RCM max 46 mm on the dynamic plant, 93 mm for its commands
replayed on the kinematic plant, while its kinematic closed loop keeps
0.0007 mm; ``docs/harness.md``, *Plant floors*).

:func:`verdict` classifies an unsafe run: ``controller`` when its kinematic
run is unsafe too, ``plant`` when it is safe there.  :func:`scenario_summary`
names a scenario ``plant-limited`` when no backend is safe on it and some are
unsafe only through the plant, with the floors (RCM max on each plant, the
best run's).

:func:`compute` runs the floors of the unsafe runs of compare folders and
records each in ``FOLDER/floor/<backend>.json`` (atomically, with the
folder's configuration and the floor settings: a later call skips what is
recorded, like ``qpbench compare`` does), then writes ``FOLDER/floor.json``
(:func:`write_summary`); the report renders the folder's page again.
"""

from __future__ import annotations

import collections
import json
from collections.abc import Callable, Mapping, Sequence
from contextlib import ExitStack
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Any

from qpbench.sim import harness
from qpbench.common import files
from qpbench.experiments import folders as folders_
from qpbench.backends.base import Backend
from qpbench.experiments.executors import LocalPool, WorkerDied
from qpbench.experiments.folders import FolderLock
from qpbench.model.effects import DYNAMIC_ONLY
from qpbench.model.sections import without
from qpbench.sim.stiff_plant import STIFF_DAMPING_RATIO, STIFF_KP, StiffPlant
from qpbench.sim.plant import MujocoPlant
from qpbench.model.problem import Problem
from qpbench.model.loading import load_problem
from qpbench.backends.registry import backend as make_backend

#: What a floor keeps of each of its runs (summary keys of ``docs/harness.md``).
FLOOR_KEYS = (
    "rcm_max_mm",
    "rcm_breach_s",
    "tip_max_mm",
    "limit_violations",
    "held_ticks",
    "torque_saturated_ticks",
    "safe",
)
#: The runs of a floor, in table order, with their column headers.
PARTS = {
    "kinematic": "kinematic",
    "dynamic_replay": "dynamic, open loop",
    "stiff_replay": "stiff, open loop",
    "stiff_closed_loop": "stiff, closed loop",
}
#: Verdicts of a run (:func:`verdict`), and labels of a scenario (:func:`scenario_label`).
VERDICTS = ("safe", "controller", "plant")
LABELS = ("safe", "plant-limited", "controller", "mixed", "unclassified")
#: The folder of the floor records, and the scenario summary, in a compare folder.
FLOOR_DIR, SUMMARY_FILE = "floor", "floor.json"
#: ``progress(label, done, total, record)``: the floor ``label`` (``folder: backend``) is recorded.
FloorProgress = Callable[[str, int, int, dict[str, Any]], None]


@dataclass(frozen=True)
class FloorSettings:
    """The stiff plant of the floors and whether to run the controller on it in closed loop too."""

    stiffness: float = STIFF_KP
    damping_ratio: float = STIFF_DAMPING_RATIO
    closed_loop: bool = False


def perfect_tracking(problem: Problem) -> Problem:
    """``problem`` on a robot that follows every command: no ``[disturbance]`` or ``[model_error]``.

    A robot that tracks perfectly is not deflected by a force or a model error; ``[sensor]`` stays.
    """
    return replace(problem, file_sections=without(problem.file_sections, DYNAMIC_ONLY))


def floor(
    problem: Problem,
    backend: str | Backend,
    duration: float | None = None,
    settings: FloorSettings = FloorSettings(),
) -> dict[str, Any]:
    """The floor runs of ``backend`` on ``problem`` (module docstring), and the stiff gains.

    :data:`FLOOR_KEYS` of each run.

    Returns ``{"kinematic": {...}, "dynamic_replay": {...}, "stiff_replay": {...},
    "stiff_closed_loop": {...} or None, "stiff": {"kp", "kd", "inner_steps"}}``,
    plain JSON values.
    """
    kinematic = harness.run(
        perfect_tracking(problem), backend, plant="kinematic", duration=duration
    )
    commands = kinematic.series["qdot_cmd"]
    stiff = StiffPlant(problem, settings.stiffness, settings.damping_ratio)
    parts = {
        "kinematic": kinematic.summary,
        "dynamic_replay": harness.replay(problem, MujocoPlant(problem), commands).summary,
        "stiff_replay": harness.replay(problem, stiff, commands).summary,
        "stiff_closed_loop": (
            harness.run(problem, backend, plant=stiff, duration=duration).summary
            if settings.closed_loop
            else None
        ),
    }
    out: dict[str, Any] = {
        name: None if s is None else {k: s.get(k) for k in FLOOR_KEYS} for name, s in parts.items()
    }
    out["stiff"] = {
        "kp": stiff.kp.tolist(),
        "kd": stiff.kd.tolist(),
        "inner_steps": stiff.inner_steps,
    }
    return files.json_ready(out)


def verdict(run: Mapping[str, Any] | None, record: Mapping[str, Any] | None) -> str | None:
    """``safe``, ``controller`` or ``plant`` for a run summary and its floor record.

    An unsafe run is the controller's when the controller is unsafe on the
    kinematic plant too (its own commands lose the trocar, break a limit or
    hold with perfect tracking), the plant's when it is safe there.  A
    crashed run, or an unsafe one without a floor (or with a crashed one),
    has no verdict: None.
    """
    if run is None or run.get("error") or "safe" not in run:
        return None
    if run["safe"]:
        return "safe"
    if record is None or record.get("error") or not record.get("kinematic"):
        return None
    return "controller" if not record["kinematic"]["safe"] else "plant"


def reason(run: Mapping[str, Any], record: Mapping[str, Any] | None) -> str:
    """A line on why :func:`verdict` says what it says, with the numbers."""
    what = verdict(run, record)
    if what is None:
        return "no floor recorded" if not run.get("error") else "run crashed"
    if what == "safe":
        return f"safe (RCM max {_mm(run.get('rcm_max_mm'))})"
    kin = record["kinematic"]
    if what == "controller":
        return "unsafe on the kinematic plant too: " + ", ".join(_faults(kin))
    parts = [
        f"safe on the kinematic plant (RCM max {_mm(kin['rcm_max_mm'])}), "
        f"{_mm(run.get('rcm_max_mm'))} on this plant"
    ]
    for key in ("dynamic_replay", "stiff_replay", "stiff_closed_loop"):
        part = record.get(key)
        if part:
            parts.append(
                f"{PARTS[key]} {_mm(part['rcm_max_mm'])}{'' if part['safe'] else ' (unsafe)'}"
            )
    return "; ".join(parts)


def _faults(summary: Mapping[str, Any]) -> list[str]:
    """What made a run unsafe: RCM breach, held ticks, limit violations (``safety_metrics``)."""
    faults = []
    if summary.get("rcm_breach_s"):
        faults.append(
            f"RCM max {_mm(summary['rcm_max_mm'])} "
            f"({summary['rcm_breach_s']:.3f} s beyond the bound)"
        )
    if summary.get("held_ticks"):
        faults.append(f"{summary['held_ticks']} held ticks")
    if summary.get("limit_violations"):
        faults.append(f"{summary['limit_violations']} ticks beyond a joint limit")
    return faults or ["unsafe"]


def _mm(value: float | None) -> str:
    return "-" if value is None else f"{value:.3g} mm"


def scenario_label(verdicts: Sequence[str | None], unsafe: int) -> str:
    """What limits a scenario, from its runs' verdicts (``unsafe`` of them unsafe).

    ``safe``: every run is; ``plant-limited``: no run is safe and some are
    unsafe only through the plant (a controller that keeps the trocar on a
    perfect robot does not on this one); ``controller``: every unsafe run is
    the controller's; ``unclassified``: an unsafe run has no floor; ``mixed``:
    some run is safe and some other unsafe through the plant (that plant can
    be handled: the failing controllers are less robust to it).
    """
    counts = collections.Counter(verdicts)
    if unsafe == 0:
        return "safe"
    if counts["controller"] + counts["plant"] < unsafe:
        return "unclassified"
    if counts["plant"] and not counts["safe"]:
        return "plant-limited"
    return "controller" if not counts["plant"] else "mixed"


def scenario_summary(
    runs: Sequence[Mapping[str, Any]], records: Mapping[str, Mapping[str, Any]]
) -> dict[str, Any]:
    """The floor summary of one compare folder: its label, the verdict of each run, and the floors.

    ``floors`` are RCM maxima (mm): over the runs the plant limits (else over
    every classified unsafe run), the smallest of each plant's: ``kinematic``,
    ``dynamic`` (the closed-loop runs themselves), and each floor run of
    :data:`PARTS`; ``floor_runs`` says over which runs.
    """
    rows = {}
    for run in runs:
        record = records.get(run["backend"])
        rows[run["backend"]] = {
            "verdict": verdict(run, record),
            "reason": reason(run, record),
            "rcm_max_mm": run.get("rcm_max_mm"),
            "safe": run.get("safe"),
            **{k: (record or {}).get(k) for k in PARTS},
        }
    unsafe = sum(1 for run in runs if run.get("safe") is False and not run.get("error"))
    label = scenario_label([row["verdict"] for row in rows.values()], unsafe)
    chosen = [name for name, row in rows.items() if row["verdict"] == "plant"] or [
        name for name, row in rows.items() if row["verdict"] == "controller"
    ]
    floors = {"dynamic": _smallest(rows[name]["rcm_max_mm"] for name in chosen)}
    for part in PARTS:
        floors[part] = _smallest((rows[name][part] or {}).get("rcm_max_mm") for name in chosen)
    counts = collections.Counter(row["verdict"] for row in rows.values())
    counts = {v: counts[v] for v in VERDICTS}
    stiff = next((r["stiff"] for r in records.values() if r.get("stiff")), None)
    return files.json_ready(
        {
            "label": label,
            "headline": headline(label, counts, unsafe, floors, stiff),
            "counts": counts,
            "unsafe": unsafe,
            "floors": floors,
            "floor_runs": chosen,
            "stiff": stiff,
            "runs": rows,
        }
    )


def headline(
    label: str,
    counts: Mapping[str, int],
    unsafe: int,
    floors: Mapping[str, float | None],
    stiff: Mapping[str, Any] | None,
) -> str:
    """One sentence saying what limits the scenario (:func:`scenario_label`), with its floors."""
    if label == "safe":
        return "Every run is safe."
    if label == "unclassified":
        missing = unsafe - counts["controller"] - counts["plant"]
        return (
            f"{missing} of {unsafe} unsafe runs have no floor "
            "(qpbench stress without --no-floor computes them)."
        )
    if label == "controller":
        return (
            f"The controllers' fault: each of the {unsafe} unsafe runs is unsafe on the kinematic "
            "plant too "
            "(perfect tracking of its own commands)."
        )
    kp = f"{max(stiff['kp']):g} Nm/rad" if stiff else "stiff"
    numbers = (
        f"floors (RCM max, best of those runs): kinematic {_mm(floors.get('kinematic'))}, "
        f"this plant {_mm(floors.get('dynamic'))} (open loop {_mm(floors.get('dynamic_replay'))}), "
        f"stiff joints ({kp}) open loop {_mm(floors.get('stiff_replay'))}"
    )
    if floors.get("stiff_closed_loop") is not None:
        numbers += f", closed loop {_mm(floors['stiff_closed_loop'])}"
    if label == "plant-limited":
        return (
            f"Plant-limited: no backend is safe, and {counts['plant']} of the {unsafe} unsafe runs "
            "keep the "
            f"trocar on the kinematic plant; {numbers}."
        )
    return (
        f"Mixed: {counts['safe']} safe, {counts['plant']} unsafe through the plant "
        "(which the safe ones "
        f"handle), {counts['controller']} the controllers' fault; {numbers}."
    )


def _smallest(values: Any) -> float | None:
    finite = [v for v in values if v is not None]
    return min(finite) if finite else None


# ---------------------------------------------------------------- records in compare folders


def record_path(folder: Path, backend: str) -> Path:
    """Where the floor record of ``backend``'s run is kept in a compare folder."""
    return Path(folder) / FLOOR_DIR / f"{files.file_stem(backend)}.json"


def record_config(folder_config: Mapping[str, Any], settings: FloorSettings) -> dict[str, Any]:
    """What a floor record is for: the compare folder's configuration and the floor settings."""
    return json.loads(
        json.dumps(files.json_ready({"run": dict(folder_config), "floor": asdict(settings)}))
    )


def load_records(folder: Path) -> dict[str, dict[str, Any]]:
    """The floor records of a compare folder's configuration (any floor settings), by backend."""
    folder = Path(folder)
    config = _read_json(folder / "config.json") or {}
    out = {}
    for path in sorted((folder / FLOOR_DIR).glob("*.json")):
        record = _read_json(path)
        if (
            isinstance(record, dict)
            and record.get("config", {}).get("run") == config
            and "backend" in record
        ):
            out[record["backend"]] = record
    return out


def _read_json(path: Path) -> Any:
    try:
        return json.loads(Path(path).read_text())
    except (OSError, ValueError):
        return None


@dataclass(frozen=True)
class FloorTask:
    """One floor to compute: a backend of a compare folder, with what a worker needs to redo it."""

    folder: str
    backend: str
    source: str
    formulation: str
    seed: int
    duration: float | None
    preset: str
    settings: tuple[tuple[str, Any], ...]
    floor: FloorSettings

    @property
    def label(self) -> str:
        return f"{Path(self.folder).name}: {self.backend}"

    def execute(self) -> dict[str, Any]:
        """The floor record (:func:`floor`), or ``{"error": ...}``: a crash is data."""
        try:
            problem = load_problem(self.source, formulation=self.formulation, seed=self.seed)
            backend = make_backend(self.backend, preset=self.preset, **dict(self.settings))
            return floor(problem, backend, self.duration, self.floor)
        except Exception as exc:  # noqa: BLE001 - recorded so the suite goes on
            return {"error": f"{type(exc).__name__}: {exc}"}


#: The floors' default settings (a frozen dataclass, shared safely).
DEFAULT_SETTINGS = FloorSettings()


def pending(folder: Path, settings: FloorSettings) -> list[FloorTask]:
    """The floors a compare folder lacks: its unsafe runs without a record of these settings."""
    folder = Path(folder)
    config = _read_json(folder / "config.json")
    if not config:
        return []
    runs = summaries(folder, config)
    wanted = record_config(config, settings)
    tasks = []
    for run in runs:
        if run.get("safe") is not False or run.get("error"):
            continue
        record = _read_json(record_path(folder, run["backend"]))
        if isinstance(record, dict) and record.get("config") == wanted and not record.get("error"):
            continue
        tasks.append(
            FloorTask(
                str(folder),
                run["backend"],
                config["source"],
                config["formulation"],
                int(config.get("seed", 0)),
                config.get("duration_s"),
                config.get("preset", "default"),
                tuple((config.get("settings") or {}).items()),
                settings,
            )
        )
    return tasks


def compute(
    folders: Sequence[Path],
    settings: FloorSettings = FloorSettings(),
    jobs: int = 1,
    progress: FloorProgress | None = None,
) -> list[dict[str, Any]]:
    """Record the missing floors of ``folders`` (:func:`pending`), then their summaries.

    Returns the records made now.  Each folder's lock
    (:class:`qpbench.experiments.folders.FolderLock`) is held throughout; the
    floors run on :class:`qpbench.experiments.executors.LocalPool` (``jobs``
    worker processes, or here): an interrupt stops them, every record written
    before it is kept, and the same call resumes.
    """
    folders = [Path(f) for f in folders]
    with ExitStack() as locks:
        fds = [locks.enter_context(FolderLock(folder)).fd for folder in folders]
        tasks = [task for folder in folders for task in pending(folder, settings)]
        written = []
        pool = LocalPool(max(1, min(jobs, len(tasks))), fds)
        for done, (task, record) in enumerate(pool.map(_execute, tasks), start=1):
            if isinstance(record, WorkerDied):
                record = {"error": str(record)}
            config = record_config(_read_json(Path(task.folder) / "config.json") or {}, settings)
            record = {"backend": task.backend, "config": config, **record}
            files.write_json(record_path(Path(task.folder), task.backend), record)
            written.append(record)
            if progress is not None:
                progress(task.label, done, len(tasks), record)
        for folder in folders:
            if (folder / "config.json").exists():
                write_summary(folder)
    return written


def _execute(task: FloorTask) -> dict[str, Any]:
    return task.execute()


def summaries(folder: Path, config: Mapping[str, Any]) -> list[dict[str, Any]]:
    """The run records of a compare folder of its configuration ``config`` (what its summary holds)."""
    return [r for r in folders_.load_records(folder) if r.get("config") == config]


def write_summary(folder: Path) -> dict[str, Any]:
    """Write ``FOLDER/floor.json`` (:func:`scenario_summary`); the summary (the report renders the page)."""
    folder = Path(folder)
    runs = summaries(folder, _read_json(folder / "config.json") or {})
    summary = scenario_summary(runs, load_records(folder))
    files.write_json(folder / SUMMARY_FILE, summary)
    return summary
