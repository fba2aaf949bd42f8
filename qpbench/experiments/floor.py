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

:mod:`qpbench.experiments.blame` reads the records: an unsafe run is the
``controller``'s when its kinematic run is unsafe too, the ``plant``'s when it
is safe there, and a scenario is ``plant-limited`` when no backend is safe on
it and some are unsafe only through the plant.

:func:`compute` runs the floors of the unsafe runs of compare folders and
records each in ``FOLDER/floor/<backend>.json`` (atomically, with the
folder's configuration and the floor settings: a later call skips what is
recorded, like ``qpbench compare`` does), then writes ``FOLDER/floor.json``
(:func:`write_summary`); the report renders the folder's page again.
"""

from __future__ import annotations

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
from qpbench.experiments.blame import scenario_summary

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
        held = [locks.enter_context(FolderLock(folder)) for folder in folders]
        fds = [lock.fd for lock in held if lock.fd is not None]  # entered: every fd is set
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
    """The run records of a compare folder of its configuration ``config``.

    What its summary holds.
    """
    return [r for r in folders_.load_records(folder) if r.get("config") == config]


def write_summary(folder: Path) -> dict[str, Any]:
    """Write ``FOLDER/floor.json`` (:func:`scenario_summary`); return the summary.

    The report renders the page.
    """
    folder = Path(folder)
    runs = summaries(folder, _read_json(folder / "config.json") or {})
    summary = scenario_summary(runs, load_records(folder))
    files.write_json(folder / SUMMARY_FILE, summary)
    return summary
