"""Command-line interface. Thin: each command parses options and calls the library.

Every user-facing problem is a PayloadIDError, printed as one sentence with exit code 2.
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path
from typing import Optional

import numpy as np
import typer
from rich.console import Console
from rich.table import Table

from payloadid.errors import PayloadIDError

app = typer.Typer(add_completion=False, no_args_is_help=True, help="Identify the payload a robot carries.",
                  pretty_exceptions_enable=False, rich_markup_mode=None)
console = Console(width=140)


def _version(value: bool):
    if value:
        from payloadid import __version__

        print(f"payloadid {__version__}")
        raise typer.Exit()


@app.callback()
def _root(version: bool = typer.Option(False, "--version", callback=_version, is_eager=True,
                                       help="print the version and exit"),
          debug: bool = typer.Option(False, "--debug", help="show the traceback of an unexpected error")):
    """Identify the payload a robot carries."""


def in_range(option: str, value, lo=None, hi=None, unit: str = "", lo_open: bool = False):
    """Numeric options are checked at the edge, with the unit in the message."""
    if value is None:
        return value
    u = f" {unit}" if unit else ""
    ok = np.isfinite(value) and (lo is None or (value > lo if lo_open else value >= lo)) and (hi is None or value <= hi)
    if not ok:
        lo_s = "" if lo is None else (f"above {lo:g}{u}" if lo_open else f"at least {lo:g}{u}")
        hi_s = "" if hi is None else f"at most {hi:g}{u}"
        raise PayloadIDError(f"{option} must be {' and '.join(x for x in (lo_s, hi_s) if x)}, got {value:g}{u}.")
    return value


def _check_known(known: Optional[Path], known_mass: Optional[float]) -> None:
    """--known and --known-mass (predict, monitor, dashboard): both or neither, the mass positive."""
    if (known is None) != (known_mass is None):
        raise PayloadIDError("--known and --known-mass go together: the run of a known mass and that mass in kg.")
    in_range("--known-mass", known_mass, 0, None, "kg", lo_open=True)


def writable(path: Optional[Path], what: str = "output") -> Optional[Path]:
    """Check an output path before any long work: its folder exists and can be written."""
    if path is None:
        return None
    import os

    folder = path.parent if str(path.parent) else Path(".")
    if path.is_dir():
        raise PayloadIDError(f"{what} {path} is a folder; give a file name.")
    if not folder.is_dir():
        raise PayloadIDError(f"{what} {path}: folder {folder} does not exist.")
    if not os.access(folder, os.W_OK) or (path.exists() and not os.access(path, os.W_OK)):
        raise PayloadIDError(f"{what} {path} cannot be written (no permission).")
    return path


def writable_folder(path: Path, what: str = "output folder") -> Path:
    import os

    probe = path
    while not probe.exists():  # the first existing ancestor must be a writable folder
        probe = probe.parent
    if not probe.is_dir():
        raise PayloadIDError(f"{what} {path}: {probe} is a file, not a folder.")
    if not os.access(probe, os.W_OK):
        raise PayloadIDError(f"{what} {path} cannot be written (no permission on {probe}).")
    return path


@app.command()
def robots():
    """List the robot catalog."""
    from payloadid.robots import get_robot, robot_names

    table = Table(title="payloadid robot catalog")
    for col in ("name", "robot", "dof", "rated payload", "log rate", "moving mass", "gear ratios", "approximate"):
        table.add_column(col, no_wrap=True)
    for n in robot_names():
        s = get_robot(n)
        gears = "/".join(f"{j.gear_ratio:g}" for j in s.joints)
        table.add_row(n, s.title, str(s.dof), f"{s.rated_payload:g} kg", f"{s.sample_rate:g} Hz",
                      f"{sum(l.mass for l in s.links):.1f} kg", gears, "yes" if s.approximate else "no")
    console.print(table)


def _design(robot, harmonics, duration, periods, span, velocity_scale, seed, criterion, maxiter,
            reciprocating=False, workspace=None):
    from payloadid.dynamics import Dynamics
    from payloadid.excitation import ExcitationConfig, design_excitation
    from payloadid.robots import resolve_robot

    spec = resolve_robot(robot)
    cfg = ExcitationConfig(harmonics=harmonics, duration=duration, periods=periods, span=span,
                           velocity_scale=velocity_scale, seed=seed, criterion=criterion, maxiter=maxiter,
                           reciprocating=reciprocating, **({} if workspace is None else {"workspace": workspace}))
    dyn = Dynamics(spec)
    t0 = time.perf_counter()
    res = design_excitation(dyn, cfg)
    return spec, dyn, res, time.perf_counter() - t0


FLOOR_OPTION = typer.Option(0.0, help="floor height in the base frame, m (default: the base plane)")
NO_FLOOR_OPTION = typer.Option(False, "--no-floor", help="no floor (a ceiling- or wall-mounted arm)")
BOX_OPTION = typer.Option(None, help="workspace box xmin,ymin,zmin,xmax,ymax,zmax in m, base frame")
MARGIN_OPTION = typer.Option(0.05, help="clearance kept from the floor, the box and between links, m")
SELF_OPTION = typer.Option(True, "--self-collision/--no-self-collision", help="keep links that are not neighbours apart")


def _workspace(floor, no_floor, box, margin, self_collision):
    """The workspace options of excite and simulate, checked."""
    from payloadid.excitation import Workspace

    in_range("--margin", margin, 0, 1, "m")
    box_v = None
    if box is not None:
        try:
            box_v = tuple(float(x) for x in box.split(","))
        except ValueError:
            raise PayloadIDError(f"--box {box!r}: expected six comma-separated numbers in m.") from None
        if len(box_v) != 6:
            raise PayloadIDError(f"--box {box!r}: expected six numbers xmin,ymin,zmin,xmax,ymax,zmax, got {len(box_v)}.")
    if floor is not None:
        in_range("--floor", floor, -10, 10, "m")
    return Workspace(floor=None if no_floor else floor, box=box_v, margin=margin, self_collision=self_collision)


@app.command()
def excite(
    robot: str = typer.Option("ur5", help="catalog name or a URDF / MJCF file"),
    harmonics: int = typer.Option(5, help="Fourier harmonics K"),
    duration: float = typer.Option(19.2, help="seconds"),
    periods: int = typer.Option(2, help="whole periods in the duration"),
    span: float = typer.Option(1.2, help="largest joint excursion from the home pose, rad"),
    velocity_scale: float = typer.Option(0.8, help="fraction of the velocity limits to use, (0, 1]"),
    seed: int = typer.Option(0),
    criterion: str = typer.Option("payload", help="payload | base: which regressor to condition"),
    maxiter: int = typer.Option(150),
    reciprocating: bool = typer.Option(False, help="cosine terms only: run one path forward, then back"),
    csv: Optional[Path] = typer.Option(None, help="write (t, q, qd, qdd) here"),
    rate: Optional[float] = typer.Option(None, help="CSV sample rate, Hz (default: the robot's)"),
    urscript: Optional[Path] = typer.Option(None, help="write a URScript program here"),
    mode: str = typer.Option("servoj", help="URScript mode: servoj | movej"),
    save: Optional[Path] = typer.Option(None, help="write the Fourier coefficients as JSON"),
    floor: Optional[float] = FLOOR_OPTION,
    no_floor: bool = NO_FLOOR_OPTION,
    box: Optional[str] = BOX_OPTION,
    margin: float = MARGIN_OPTION,
    self_collision: bool = SELF_OPTION,
    plot: Optional[Path] = typer.Option(None, help="draw the joint paths and the flange path (PNG)"),
):
    """Design an optimal Fourier excitation and export it. Every link stays above the floor,
    inside the box and clear of the others (capsule model), checked at 1 kHz."""
    from payloadid.excitation import check_limits, check_workspace, write_csv, write_urscript

    if mode not in ("servoj", "movej"):
        raise PayloadIDError(f"--mode must be 'servoj' or 'movej', got {mode!r}.")
    in_range("--harmonics", harmonics, 1, 50)
    in_range("--duration", duration, 0, 3600, "s", lo_open=True)
    in_range("--periods", periods, 1, 1000)
    in_range("--span", span, 0, 2 * np.pi, "rad", lo_open=True)
    in_range("--maxiter", maxiter, 1)
    in_range("--rate", rate, 0, 100000, "Hz", lo_open=True)
    for path, what in ((csv, "--csv"), (urscript, "--urscript"), (save, "--save"), (plot, "--plot")):
        writable(path, what)
    ws = _workspace(floor, no_floor, box, margin, self_collision)
    spec, dyn, res, secs = _design(robot, harmonics, duration, periods, span, velocity_scale, seed, criterion, maxiter,
                                   reciprocating, ws)
    problems = check_limits(spec, res.trajectory) + check_workspace(dyn, res.trajectory, ws)
    console.print(f"{spec.title}: condition number {res.cond_initial:.1f} (initial) -> {res.cond:.2f} (optimised), "
                  + (f"the stored design of these settings ({res.iterations} iterations when made)" if res.stored
                     else f"{res.iterations} iterations, {secs:.1f} s") + "; limits and workspace at 1 kHz: "
                  f"{'ok' if not problems else problems}")
    if plot:
        from payloadid.excitation.workspace import Capsules
        from payloadid.plots import plot_excitation

        _, q, _, _ = res.trajectory.sample(200.0)
        plot_excitation(spec, res.trajectory, Capsules(dyn, ws).points(q), plot, ws)
        console.print(f"wrote {plot}")
    if csv:
        write_csv(csv, spec, res.trajectory, rate or spec.sample_rate)
        console.print(f"wrote {csv}")
    if urscript:
        write_urscript(urscript, spec, res.trajectory, mode)
        console.print(f"wrote {urscript}")
    if save:
        save.write_text(json.dumps({"robot": spec.name, **res.trajectory.to_dict()}, indent=1))
        console.print(f"wrote {save}")


def _benchmark_run(suite, out, quick, force, executor, address, workers, methods, real_data, seed, sizes=None,
                   title=None, command=None):
    """The shared body of benchmark and demo: checks first, then the suites, then the report."""
    from payloadid.evaluation import run_benchmark
    from payloadid.evaluation.methods import check_methods
    from payloadid.evaluation.suites import check_suite
    from payloadid.executors import get_executor

    check_suite(suite)
    in_range("--workers", workers, 0, 1024)
    names = None if methods is None else [m.strip() for m in methods.split(",") if m.strip()]
    if names is not None:
        if not names:
            raise PayloadIDError("--methods names no method.")
        check_methods(names)
    writable_folder(out, "--out")
    if out.exists() and not out.is_dir():
        raise PayloadIDError(f"--out {out} is a file, not a folder.")
    if out.is_dir() and any(out.iterdir()) and not force:
        raise PayloadIDError(f"--out {out} exists and is not empty; pass --force to overwrite it.")
    ex = get_executor(executor, address, workers or None)
    t0 = time.perf_counter()
    try:
        doc = run_benchmark(suite, out, quick=quick, force=True, executor=ex, methods=names, real_data=real_data,
                            seed=seed, sizes=sizes, title=title,
                            log=lambda m: console.print(f"[{time.perf_counter() - t0:5.0f} s] {m}", highlight=False),
                            command=command)
    finally:
        ex.close()
    return doc


def _print_tables(doc, only=None):
    for sname, s in doc["suites"].items():
        for t in s["tables"]:
            if only is not None and t["name"] not in only:
                continue
            table = Table(title=t["title"])
            for c in t["columns"]:
                table.add_column(c)
            for row in t["rows"]:
                table.add_row(*["-" if v is None else (f"{v:.4g}" if isinstance(v, float) else str(v)) for v in row])
            console.print(table)
            if t["note"]:
                console.print(t["note"], highlight=False)


EXECUTOR_OPTION = typer.Option("local", help="where simulations and sweeps run: local (processes) | ray")
ADDRESS_OPTION = typer.Option(None, help="Ray cluster address, HOST:PORT or ray://HOST:PORT (default: a local Ray "
                                         "instance; --executor ray)")


@app.command()
def benchmark(
    suite: str = typer.Argument(..., help="seed2 | seed1 | robust | limit | real | all, or several comma-separated"),
    out: Path = typer.Option(..., help="folder for results.json, report.html, report.md and figures/"),
    quick: bool = typer.Option(False, help="a small version that runs in minutes (default: the full run)"),
    force: bool = typer.Option(False, help="overwrite a folder that is not empty"),
    executor: str = EXECUTOR_OPTION,
    address: Optional[str] = ADDRESS_OPTION,
    workers: int = typer.Option(0, help="local processes or Ray CPUs (0: all cores)"),
    methods: Optional[str] = typer.Option(None, help="comma-separated methods (default: all the suite has)"),
    real_data: Optional[Path] = typer.Option(None, "--real-data", help="folder of real recordings with labels.csv "
                                                                         "(file,mass_kg) for the real suite"),
    seed: int = typer.Option(0),
):
    """Re-run the seeds' experiments, the model-mismatch suite, the physical limit and real
    recordings; write every figure to results.json and a self-contained HTML report."""
    command = "payloadid benchmark " + " ".join(sys.argv[2:]) if len(sys.argv) > 2 else None
    doc = _benchmark_run(suite, out, quick, force, executor, address, workers, methods, real_data, seed,
                         command=command)
    _print_tables(doc)
    console.print(f"wall time {doc['wall_s']:.0f} s; report: {out / 'report.html'} (and report.md, results.json)",
                  highlight=False)


@app.command()
def demo(out: Path = typer.Option(Path("payloadid-demo"), help="folder for the report (overwritten)"),
         seed: int = typer.Option(0, help="seed of the twin's true robot, noise and training"),
         executor: str = EXECUTOR_OPTION, workers: int = typer.Option(0, help="processes (0: all cores)")):
    """The main job on a built-in default: simulate a small UR5 dataset on the digital twin,
    calibrate and identify with TS, train the default network, evaluate both on unseen loads
    against the Cramer-Rao bound, and write an HTML report."""
    from payloadid.evaluation.suites import SIZES
    from payloadid.vendors import emit

    doc = _benchmark_run("demo", out, False, True, executor, None, workers, None, None, seed, sizes=SIZES["demo"],
                         title="payloadid demo: UR5 twin", command="payloadid demo")
    _print_tables(doc)
    raw = doc["suites"]["demo"]["raw"]["methods"]["TS"]["tests"]["seed2-ur5-unseen"]
    k = int(np.argmin(np.abs(np.asarray(raw["truth"]) - 2.5)))
    console.print(f"TS on the {raw['truth'][k]:g} kg run: {raw['estimate'][k]:.4f} kg, std {raw['std'][k] * 1e3:.1f} g; "
                  "for the controller: " + emit("urscript", raw["estimate"][k], np.asarray(raw["com"][k]), None),
                  highlight=False)
    console.print(f"wall time {doc['wall_s']:.0f} s; report: {out / 'report.html'}", highlight=False)


DRIVE_OPTION = typer.Option(None, "--drive", help="JSON of the drive figures per joint (gear_ratio, torque_constant, "
                                                 "efficiency; optional rated_payload), e.g. for a URDF robot")


def _robot(robot: str, drive: Optional[Path] = None):
    from payloadid.robots import resolve_robot
    from payloadid.robots.loader import with_drive

    spec = resolve_robot(robot)
    return with_drive(spec, drive) if drive is not None else spec


MAP_OPTION = typer.Option(None, "--map", help="generic format: signal=column,... (t=time,q=q0;q1;...,current=...)")


def parse_map(text: Optional[str]) -> Optional[dict]:
    """'t=time,q=a;b;c,current=i1;i2;i3' -> {'t': 'time', 'q': ['a', 'b', 'c'], ...}."""
    if not text:
        return None
    out = {}
    for part in text.split(","):
        if "=" not in part:
            raise PayloadIDError(f"--map: {part!r} is not signal=column (several columns separated by ';').")
        k, v = (x.strip() for x in part.split("=", 1))
        cols = [c.strip() for c in v.split(";") if c.strip()]
        if not k or not cols:
            raise PayloadIDError(f"--map: {part!r} names no signal or no column.")
        out[k] = cols[0] if k == "t" else cols
    return out


def _read_run(spec, path: Path, format: Optional[str], mapping: Optional[dict], start=None, stop=None):
    from payloadid.recording import read_recording
    from payloadid.signal import cut

    rec = read_recording(path, format=format, mapping=mapping)
    made_on = rec.meta.get("robot")
    if made_on and made_on != spec.name:
        raise PayloadIDError(f"{path} was recorded on robot {made_on!r}, not {spec.name!r}.")
    if rec.dof != spec.dof:
        raise PayloadIDError(f"{path} has {rec.dof} joints; robot {spec.name} has {spec.dof}.")
    return cut(rec, start, stop) if start is not None or stop is not None else rec


def _loaded_files(paths: list[Path], unloaded: Path) -> list[Path]:
    """--loaded given once or more; a folder stands for the recordings in it (but the unloaded run)."""
    from payloadid.recording.dataset import INDEX

    out = []
    for p in paths:
        if p.is_dir():
            files = sorted(f for f in p.iterdir() if f.is_file() and f.name != INDEX
                           and f.suffix.lower() in (".csv", ".parquet", ".txt") and f.resolve() != unloaded.resolve())
            if not files:
                raise PayloadIDError(f"--loaded folder {p} holds no .csv or .parquet recordings.")
            out += files
        else:
            _not_unloaded(p, unloaded)
            out.append(p)
    return out


def _not_unloaded(loaded: Path, unloaded: Path) -> None:
    """A loaded run named by the unloaded run's own path: one sentence, not a mass of zero."""
    if loaded.exists() and unloaded.exists() and loaded.resolve() == unloaded.resolve():
        raise PayloadIDError(f"--loaded {loaded} is the --unloaded run itself; give the run that carries the payload.")


def _signal_config(filter: str, cutoff: float, trim: float):
    from payloadid.signal import SignalConfig

    in_range("--cutoff", cutoff, 0, 1000, "Hz", lo_open=True)
    in_range("--trim", trim, 0, 3600, "s")
    return SignalConfig(filter=filter, cutoff=cutoff, trim=trim)


def _cut_range(start, stop):
    in_range("--start", start, 0, None, "s")
    in_range("--stop", stop, 0, None, "s", lo_open=True)
    if start is not None and stop is not None and stop <= start:
        raise PayloadIDError(f"--stop ({stop:g} s) must be after --start ({start:g} s).")


@app.command()
def calibrate(
    robot: str = typer.Option(..., help="catalog name or a URDF / MJCF file"),
    unloaded: list[Path] = typer.Option(..., help="run without the reference mass (once per pair)"),
    loaded: list[Path] = typer.Option(..., help="the same trajectory carrying the reference mass (once per pair)"),
    mass: list[float] = typer.Option(..., help="reference mass, kg (once per pair)"),
    out: Path = typer.Option(..., help="calibration file to write (JSON)"),
    format: Optional[str] = typer.Option(None, help="reader format for the files (default: detected)"),
    map: Optional[str] = MAP_OPTION,
    filter: str = typer.Option("butterworth", help="butterworth | moving_average | rloess | none"),
    cutoff: float = typer.Option(10.0, help="low-pass cut-off, Hz"),
    trim: float = typer.Option(0.5, help="seconds dropped at each end"),
    start: Optional[float] = typer.Option(None, help="use the unloaded runs from this time on (s, their own clock)"),
    stop: Optional[float] = typer.Option(None, help="use the unloaded runs up to this time (s, their own clock)"),
    per_joint_tol: float = typer.Option(0.02, help="a joint's scale counts as determined by the data when its "
                                                   "relative std is below this"),
    inertia: str = typer.Option("mass_com", help="reference body: auto or mass_com (mass and COM; a reference is "
                                                 "compact) | full | point (mass at the flange origin)"),
    nuisance: str = typer.Option("auto", help="auto (chosen by cross-validation) | none | load | offset | offset+load"),
    braking: str = typer.Option("auto", help="the drive's braking ratio per joint (torque per ampere braking / "
                                               "driving): auto (where the held-out error asks for it) | true | false"),
    drive: Optional[Path] = DRIVE_OPTION,
):
    """Estimate the current-to-torque gain correction from known reference masses: give
    --unloaded, --loaded and --mass once per pair (several masses or days in one fit)."""
    from payloadid.identification import calibrate as run_calibration
    from payloadid.identification.calibration import file_sha256

    if braking not in ("auto", "true", "false"):
        raise PayloadIDError(f"--braking must be auto, true or false, not {braking!r}.")

    if not len(unloaded) == len(loaded) == len(mass):
        raise PayloadIDError(f"give --unloaded, --loaded and --mass once per reference pair; got {len(unloaded)}, "
                             f"{len(loaded)} and {len(mass)}.")
    for m in mass:
        in_range("--mass", m, 0, None, "kg", lo_open=True)
    for pu, pl in zip(unloaded, loaded):
        _not_unloaded(pl, pu)
    in_range("--per-joint-tol", per_joint_tol, 0, 1, lo_open=True)
    _cut_range(start, stop)
    writable(out, "--out")
    sig = _signal_config(filter, cutoff, trim)
    spec = _robot(robot, drive)
    mapping = parse_map(map)
    us = [_read_run(spec, p, format, mapping, start, stop) for p in unloaded]
    ls = [_read_run(spec, p, format, mapping) for p in loaded]
    hashes = {f"{role}{k if len(mass) > 1 else ''}": file_sha256(p) for k, (pu, pl) in enumerate(zip(unloaded, loaded))
              for role, p in (("unloaded", pu), ("loaded", pl))}
    cal = run_calibration(spec, us, ls, list(mass), sig, per_joint_tol=per_joint_tol, sources=hashes,
                          inertia="mass_com" if inertia == "auto" else inertia, nuisance=nuisance,
                          braking=braking if braking == "auto" else braking == "true")
    cal.write(out)
    table = Table(title=f"gain calibration, {spec.name}, reference {', '.join(f'{m:g}' for m in mass)} kg")
    br = cal.braking_ratio
    for col in ("joint", "nominal N.m/A", "scale", "std", "determined by", "calibrated N.m/A") + (
            ("braking ratio", "std") if br is not None else ()):
        table.add_column(col)
    for j in range(spec.dof):
        table.add_row(str(j + 1), f"{cal.nominal_torque_per_amp[j]:.4f}", f"{cal.scales[j]:.4f}",
                      f"{cal.scale_std[j]:.4f}", "data" if cal.per_joint[j] else "prior", f"{cal.gains[j]:.4f}",
                      *((f"{br[j]:.3f}", f"{cal.braking_ratio_std[j]:.3f}") if br is not None else ()))
    console.print(table)
    for n in cal.notes:
        console.print(n)
    if cal.leave_one_out:
        t = Table(title="leave-one-out: each pair identified (TS) with the calibration of the others")
        for col in ("pair", "mass kg", "estimate kg", "error %", "std %", "within 2 std"):
            t.add_column(col)
        for r in cal.leave_one_out:
            t.add_row(str(r["pair"] + 1), f"{r['mass_kg']:g}", f"{r['estimate_kg']:.4f}",
                      f"{r['error_kg'] / r['mass_kg'] * 100:+.2f}", f"{r['std_kg'] / r['mass_kg'] * 100:.2f}",
                      "yes" if abs(r["error_kg"]) <= 2 * r["std_kg"] else "no")
        console.print(t)
    console.print(f"wrote {out}")


@app.command()
def identify(
    robot: str = typer.Option(..., help="catalog name or a URDF / MJCF file"),
    unloaded: Path = typer.Option(..., help="run without the payload"),
    loaded: list[Path] = typer.Option(..., help="the same trajectory carrying the payload; give it several times, "
                                                "or a folder, to identify each run"),
    calibration: Optional[Path] = typer.Option(None, help="calibration file from payloadid calibrate"),
    gains: Optional[str] = typer.Option(None, help="torque per ampere of each joint, N.m/A, comma-separated "
                                                    "(instead of a calibration)"),
    method: str = typer.Option("ts", help="ts | gp | pd"),
    as_json: bool = typer.Option(False, "--json", help="print one JSON object per loaded run, one a line"),
    out: Optional[Path] = typer.Option(None, help="write the JSON result(s) here (one object a line)"),
    plot: Optional[Path] = typer.Option(None, help="draw the aligned runs and the torque fit per joint (PNG; TS; "
                                                   "with several loaded runs, one file each: NAME-1.png, ...)"),
    emit: Optional[str] = typer.Option(None, help="urscript | kuka | abb: print the controller's payload line"),
    format: Optional[str] = typer.Option(None, help="reader format for the files (default: detected)"),
    map: Optional[str] = MAP_OPTION,
    inertia: str = typer.Option("auto", help="auto | full | mass_com"),
    filter: str = typer.Option("butterworth", help="butterworth | moving_average | rloess | none"),
    cutoff: float = typer.Option(10.0, help="low-pass cut-off, Hz"),
    trim: float = typer.Option(0.5, help="seconds dropped at each end"),
    start: Optional[float] = typer.Option(None, help="use the unloaded run from this time on (s, its own clock); "
                                                     "the loaded run is aligned to what is kept"),
    stop: Optional[float] = typer.Option(None, help="use the unloaded run up to this time (s, its own clock)"),
    drive: Optional[Path] = DRIVE_OPTION,
):
    """Identify the payload from an unloaded and a loaded run of one trajectory."""
    from payloadid.identification import METHODS, Calibration
    from payloadid.identification.calibration import file_sha256
    from payloadid.vendors import EMITTERS, emit as emit_line

    if method not in METHODS:
        raise PayloadIDError(f"unknown --method {method!r}; choose one of {', '.join(METHODS)}.")
    if emit is not None and emit not in EMITTERS:
        raise PayloadIDError(f"unknown --emit {emit!r}; choose one of {', '.join(EMITTERS)}.")
    _cut_range(start, stop)
    writable(out, "--out")
    writable(plot, "--plot")
    if plot is not None and method != "ts":
        raise PayloadIDError("--plot draws TS's torque fit; use it with --method ts.")
    sig = _signal_config(filter, cutoff, trim)
    spec = _robot(robot, drive)
    mapping = parse_map(map)
    cal = None
    if calibration is not None:
        cal = Calibration.read(calibration)
        cal.check_robot(spec.name, str(calibration))
    g = None
    if gains is not None:
        if cal is not None:
            raise PayloadIDError("give either --gains or --calibration, not both.")
        try:
            g = [float(x) for x in gains.split(",")]
        except ValueError:
            raise PayloadIDError(f"--gains {gains!r}: expected {spec.dof} comma-separated numbers.") from None
    files = _loaded_files(loaded, unloaded)
    u = _read_run(spec, unloaded, format, mapping, start, stop)
    used = set(cal.data_sha256.values()) if cal is not None else set()
    u_hash = file_sha256(unloaded) if used else None
    results, lines = [], []
    for path in files:
        lo = _read_run(spec, path, format, mapping)
        est = METHODS[method](spec, inertia=inertia, signal=sig, calibration=cal, gains=g)
        t0 = time.perf_counter()
        try:
            est.fit(lo, u)
        except PayloadIDError as e:
            if len(files) == 1:
                raise
            results.append({"loaded": str(path), "error": str(e)})
            continue
        secs = time.perf_counter() - t0
        res = est.result()
        res["loaded"], res["unloaded"], res["fit_time_s"] = str(path), str(unloaded), secs
        if used and file_sha256(path) in used and u_hash in used:
            res["warnings"].append(f"{path} and {unloaded} are the calibration's own pair: this result only "
                                   "repeats the reference mass and says nothing about accuracy.")
        if est.mass_ > spec.rated_payload:
            res["warnings"].append(f"the identified mass {est.mass_:.3g} kg is above the rated payload of "
                                   f"{spec.title} ({spec.rated_payload:g} kg): check --robot and the files.")
        if emit:
            res["emit"] = emit_line(emit, est.mass_, est.com_, est.inertia_)
        if plot is not None:
            from payloadid.plots import plot_identification

            target = plot if len(files) == 1 else plot.with_name(f"{plot.stem}-{len(lines) + 1}{plot.suffix}")
            plot_identification(est, target, f"{path.name}: {est.mass_:.4f} +- {est.mass_std_:.4f} kg (TS)")
            res["plot"] = str(target)
        results.append(res)
        lines.append((path, est, res, secs))
    if out is not None:
        out.write_text("".join(json.dumps(r) + "\n" for r in results))
    if as_json:
        for r in results:
            print(json.dumps(r))
        return
    if len(files) > 1:
        _batch_table(spec, method, results)
    else:
        _result_table(spec, method, *lines[0][1:])
    if out is not None:
        console.print(f"wrote {out}")


def _batch_table(spec, method, results):
    table = Table(title=f"payloads of {spec.name} by {method.upper()}")
    for col in ("loaded run", "mass kg", "std kg", "COM x mm", "COM y mm", "COM z mm", "warnings"):
        table.add_column(col)
    for r in results:
        if "error" in r:
            table.add_row(Path(r["loaded"]).name, "failed", "", "", "", "", r["error"])
            continue
        c = [f"{x * 1e3:.1f}" for x in r["com_m"]]
        table.add_row(Path(r["loaded"]).name, f"{r['mass_kg']:.4f}", f"{r['mass_std_kg']:.4f}", *c,
                      str(len(r["warnings"])))
    console.print(table)


def _result_table(spec, method, est, res, secs):
    table = Table(title=f"payload of {spec.name} by {method.upper()} ({secs * 1e3:.0f} ms)")
    for col in ("quantity", "value", "std", "unit"):
        table.add_column(col)
    table.add_row("mass", f"{est.mass_:.4f}", f"{est.mass_std_:.4f}", "kg")
    for k, n in enumerate("xyz"):
        table.add_row(f"COM {n}", f"{est.com_[k] * 1e3:.2f}", f"{est.com_std_[k] * 1e3:.2f}", "mm")
    names = ("Ixx", "Iyy", "Izz", "Ixy", "Ixz", "Iyz")
    if est.inertia_ is not None:
        for k, n in enumerate(names):
            table.add_row(n, f"{est.inertia_[k]:.5f}", f"{est.inertia_std_[k]:.5f}", "kg m2 (about COM)")
    else:
        table.add_row("inertia", "not identified", "", "")
    console.print(table)
    for w in res["warnings"]:
        console.print(f"warning: {w}")
    if "emit" in res:
        print(res["emit"])


@app.command()
def simulate(
    protocol: Optional[str] = typer.Argument(None, help="protocol name (see --list)"),
    list_: bool = typer.Option(False, "--list", help="list the protocols and exit"),
    out: Path = typer.Option(Path("data/sim"), help="output folder"),
    seed: int = typer.Option(0),
    config: Optional[Path] = typer.Option(None, help="JSON file of twin settings (TwinConfig fields) or a twin file "
                                                     "from fit-twin (stress: adds members drawn around it)"),
    full: bool = typer.Option(False, help="the seeds' full sizes instead of the small defaults"),
    workers: int = typer.Option(0, help="processes (0: all cores)"),
    limit: Optional[int] = typer.Option(None, help="only the first N recordings (stress: the first N members)"),
    floor: Optional[float] = FLOOR_OPTION,
    no_floor: bool = NO_FLOOR_OPTION,
    box: Optional[str] = BOX_OPTION,
    margin: float = MARGIN_OPTION,
    self_collision: bool = SELF_OPTION,
    trajectory_from: Optional[Path] = typer.Option(None, "--trajectory-from",
                                                   help="replay: the recording whose motion the twin runs"),
    robot: Optional[str] = typer.Option(None, help="replay: catalog name (default: the twin file's robot)"),
    masses: str = typer.Option("0", help="replay: payload masses, kg, comma-separated"),
    repetitions: int = typer.Option(1, help="replay: runs of each mass"),
    com_spread: float = typer.Option(0.0, help="replay: m, each run's payload centre of mass drawn within this "
                                               "radius of 5 cm out from the flange"),
    format: Optional[str] = typer.Option(None, help="replay: reader format of --trajectory-from"),
    executor: str = EXECUTOR_OPTION,
    address: Optional[str] = ADDRESS_OPTION,
):
    """Make a dataset of twin recordings from a named protocol, or (protocol replay) of a real
    run's motion: simulate replay --trajectory-from RUN.csv --config twin.json --masses 0,1,2."""
    from rich.progress import Progress

    from payloadid.sim import PROTOCOLS, protocol_runs, read_twin
    from payloadid.sim import simulate as run_sim

    from payloadid.sim.suite import SUITE, suite_size, write_suite

    if list_:
        for name, p in PROTOCOLS.items():
            print(f"{name}: {p.description}")
        print("replay: a recording's motion (--trajectory-from) run by the twin with --masses, --repetitions times")
        print(f"stress: the model-mismatch suite, {len(SUITE)} twins whose effects differ in form "
              "(payloadid.sim.suite), 6 runs each")
        return
    if protocol is None:
        raise PayloadIDError("simulate needs a protocol name; see payloadid simulate --list.")
    if protocol == "stress":
        from payloadid.sim.suite import members_around

        in_range("--limit", limit, 1)
        writable_folder(out, "--out")
        members = [m.name for m in SUITE][:limit]
        extra = ()
        if config is not None:  # a fitted twin: add the members drawn around it
            robot_of, twin_cfg, _ = read_twin(config)
            if robot_of is None:
                raise PayloadIDError(f"simulate stress --config takes a twin file from payloadid fit-twin; {config} "
                                     "names no robot.")
            extra = members_around(robot_of, twin_cfg, label=f"{robot_of}-fitted")
        total = suite_size(members) + suite_size([m.name for m in extra]) if extra else suite_size(members)
        with Progress(console=console) as bar:
            task = bar.add_task(f"stress: {total} recordings", total=total)
            rows = write_suite(out, members, progress=lambda k=1: bar.advance(task, k), extra=extra)
        console.print(f"wrote {len(rows)} recordings and index.parquet to {out}")
        return
    twin_robot, cfg = (None, None) if config is None else read_twin(config)[:2]
    if protocol == "replay":
        _simulate_replay(trajectory_from, robot, twin_robot, cfg, masses, repetitions, out, seed, workers, format,
                         com_spread)
        return
    if trajectory_from is not None:
        raise PayloadIDError("--trajectory-from goes with protocol replay: payloadid simulate replay --trajectory-from "
                             "RUN.csv ...")
    if protocol not in PROTOCOLS:
        raise PayloadIDError(f"unknown protocol {protocol!r}; known: {', '.join(PROTOCOLS)}, replay, stress.")
    in_range("--limit", limit, 1)
    in_range("--workers", workers, 0, 1024)
    writable_folder(out, "--out")
    ws = _workspace(floor, no_floor, box, margin, self_collision)
    proto = PROTOCOLS[protocol]
    if twin_robot is not None and twin_robot not in proto.robots:
        raise PayloadIDError(f"{config} is a twin of robot {twin_robot!r}; protocol {protocol} runs "
                             f"{', '.join(proto.robots)}.")
    n = len(protocol_runs(proto, full)[:limit])
    from payloadid.executors import get_executor

    ex = get_executor(executor, address, workers or None)
    try:
        with Progress(console=console) as bar:
            task = bar.add_task(f"{protocol}: {n} recordings", total=n)
            rows = run_sim(proto, out, seed=seed, cfg=cfg, full=full, workers=workers or None, limit=limit,
                           progress=lambda k=1: bar.advance(task, k), workspace=ws, executor=ex)
    finally:
        ex.close()
    console.print(f"wrote {len(rows)} recordings and index.parquet to {out}")
    from payloadid.recording import Dataset

    for e in Dataset(out).meta.get("excitations", []):
        if not e["stored"]:
            console.print(f"note: the excitation of {e['robot']} (seed {seed}) was designed here, not taken from the "
                          "stored designs; the design search can end elsewhere on another kind of machine, so this "
                          "dataset may not come out the same there.")


def _same_robot(twin, twin_robot, robot) -> None:
    """A twin file that names its robot is used only for that robot."""
    if robot is not None and twin_robot is not None and robot != twin_robot:
        raise PayloadIDError(f"{twin} is a twin of robot {twin_robot!r}, not {robot!r}.")


def _masses(text: str, spec) -> list[float]:
    """--masses: comma-separated kg, each from 0 to the robot's rated payload."""
    try:
        ms = [float(x) for x in text.split(",") if x.strip()]
    except ValueError:
        raise PayloadIDError(f"--masses {text!r}: expected comma-separated numbers in kg.") from None
    if not ms:
        raise PayloadIDError("--masses names no mass.")
    for m in ms:
        in_range("--masses", m, 0, spec.rated_payload, "kg")
    return ms


def _simulate_replay(path, robot, twin_robot, cfg, masses, repetitions, out, seed, workers, format, com_spread):
    from rich.progress import Progress

    from payloadid.sim import simulate_replay, trajectory_from

    if path is None:
        raise PayloadIDError("simulate replay needs --trajectory-from RUN (the recording whose motion to run).")
    name = robot or twin_robot
    if name is None:
        raise PayloadIDError("simulate replay needs --robot (or a --config twin file that names its robot).")
    _same_robot("--config", twin_robot, robot)
    spec = _robot(name)
    ms = _masses(masses, spec)
    in_range("--repetitions", repetitions, 1, 10000)
    in_range("--workers", workers, 0, 1024)
    in_range("--com-spread", com_spread, 0, 2, "m")
    writable_folder(out, "--out")
    rec = _read_run(spec, path, format, None)
    traj, rep = trajectory_from(rec)
    console.print(f"trajectory from {path}: {rep['duration_s']:.1f} s, quintic spline with {rep['knots']} knots; "
                  f"position error RMS {max(rep['position_rms_rad']) * 1e3:.3f} mrad (worst joint), largest "
                  f"{max(rep['position_max_rad']) * 1e3:.2f} mrad"
                  + (f"; velocity RMS {max(rep['velocity_rms_rad_s']):.4f} rad/s" if "velocity_rms_rad_s" in rep else ""))
    rate = 1.0 / float(np.median(np.diff(rec.t)))
    n = len(ms) * repetitions
    with Progress(console=console) as bar:
        task = bar.add_task(f"replay: {n} recordings", total=n)
        rows = simulate_replay(spec.name, traj, ms, repetitions, out, seed=seed, cfg=cfg, rate=rate,
                               workers=workers or None, progress=lambda k=1: bar.advance(task, k),
                               com_spread=com_spread)
    console.print(f"wrote {len(rows)} recordings and index.parquet to {out}")


def _f(x, scale=1.0, digits=2):
    return "n/a" if x is None or not np.isfinite(x) else f"{x * scale:.{digits}f}"


@app.command("fit-twin")
def fit_twin(
    runs: list[Path] = typer.Argument(..., help="unloaded runs of the robot (any trajectory; several days welcome)"),
    robot: str = typer.Option(..., help="catalog name or a URDF / MJCF file"),
    out: Path = typer.Option(..., help="twin file to write (JSON; simulate --config takes it)"),
    calibration: Optional[Path] = typer.Option(None, help="calibration file (payloadid calibrate): the torque per "
                                                          "ampere from a reference-mass pair"),
    format: Optional[str] = typer.Option(None, help="reader format for the files (default: detected)"),
    map: Optional[str] = MAP_OPTION,
    drive: Optional[Path] = DRIVE_OPTION,
    published_links: bool = typer.Option(False, "--published-links", help="keep the robot's published link "
                                         "parameters instead of fitting the arm's own rigid body"),
):
    """Fit a twin of your own robot from its unloaded logs: its rigid body, friction per joint, current noise
    and its correlation, standstill hold, position ripple, the controller's target current,
    the log's clock and decimals. Without --calibration the torque per ampere is the
    controller's own (from its target current and torque)."""
    from payloadid.identification import Calibration
    from payloadid.identification.twinfit import fit_twin as run_fit, write_twin

    writable(out, "--out")
    spec = _robot(robot, drive)
    gains = None
    if calibration is not None:
        cal = Calibration.read(calibration)
        cal.check_robot(spec.name, str(calibration))
        gains = cal.gains
    mapping = parse_map(map)
    recs = [_read_run(spec, p, format, mapping) for p in runs]
    t0 = time.perf_counter()
    cfg, rep = run_fit(spec, recs, gains=gains, names=[str(p) for p in runs], links=not published_links)
    write_twin(out, spec, cfg, rep)
    table = Table(title=f"twin of {spec.name} from {len(runs)} run(s), {time.perf_counter() - t0:.1f} s; torque per "
                        f"ampere: {rep['gain_source']}")
    for col in ("joint", "Coulomb N.m", "viscous N.m s/rad", "load share", "friction explained", "noise rest mA",
                "noise moving mA", "AR1", "ripple N.m", "k / nominal", "ctrl comp N.m"):
        table.add_column(col)
    expl = np.nanmedian(np.array([r["friction_explained"] for r in rep["runs"]], float), 0)
    rip = np.asarray(cfg.ripple_nm).reshape(spec.dof, -1, 2)
    for j in range(spec.dof):
        table.add_row(str(j + 1), _f(cfg.coulomb_nm[j]), _f(cfg.viscous_nms[j]), _f(cfg.load_friction_joints[j], 1, 3),
                      _f(expl[j], 100, 1) + " %", _f(cfg.noise_rest[j], 1e3, 0), _f(cfg.noise_moving[j], 1e3, 0),
                      _f(cfg.noise_ar1_joints[j]), _f(float(np.hypot(rip[j, :, 0], rip[j, :, 1]).max())),
                      _f(cfg.gain_scales[j], 1, 3),
                      "none" if cfg.target_coulomb_nm is None else f"{cfg.target_coulomb_nm[j]:.1f}")
    console.print(table)
    clock = ("uniform" if cfg.clock_period is None else
             f"{cfg.clock_period * 1e3:.2f} ms mean on {cfg.clock_tick * 1e3:g} ms ticks (jitter "
             f"{cfg.clock_jitter * 1e3:.2f} ms)")
    lk = rep.get("links")
    if lk:
        held = lk["held_out_rms_nm"]
        console.print("rigid body: the arm's own, fitted (masses " + ", ".join(_f(x) for x in lk["mass_kg"]) +
                      " kg; rotor inertias " + ", ".join(_f(x, 1, 3) for x in lk["armature"]) + " kg m^2). Torque "
                      "residual on each run left out of the fit, published links -> fitted, N.m: " +
                      ", ".join(f"{_f(a)} -> {_f(b)}" for a, b in zip(held["published"], held["fitted"])))
    else:
        scale = np.nanmedian(np.array([r["model_torque_scale"] for r in rep["runs"]], float), 0)
        console.print("rigid-body torque beyond the published model (share of it, median over runs; not in the twin, "
                      "whose links are the published ones): " + ", ".join(_f(x, 100, 0) + " %" for x in scale))
    console.print(f"clock: {clock}; dropped {cfg.drop_rate * 100:.2f} %; decimals {cfg.log_decimals}; drive integral "
                  f"{cfg.pd_integral:g} rad/s; friction spread across runs {cfg.friction_spread * 100:.0f} %")
    console.print(f"wrote {out}")


@app.command("validate-twin")
def validate_twin(
    run: Path = typer.Argument(..., help="a real run (best one the twin was not fitted on)"),
    twin: Path = typer.Option(..., help="twin file from payloadid fit-twin"),
    robot: Optional[str] = typer.Option(None, help="catalog name (default: the twin file's robot)"),
    seed: int = typer.Option(0, help="seed of the twin's run"),
    as_json: bool = typer.Option(False, "--json", help="print the rows as one JSON object"),
    format: Optional[str] = typer.Option(None, help="reader format (default: detected)"),
    map: Optional[str] = MAP_OPTION,
):
    """Run the real run's motion on the twin and compare, statistic by statistic and joint by
    joint: a row passes within 25 % of the real value or inside the range of the runs the
    twin was fitted on."""
    from payloadid.identification.twinfit import compare
    from payloadid.sim import read_twin

    twin_robot, cfg, rep = read_twin(twin)
    _same_robot(twin, twin_robot, robot)
    if robot is None and twin_robot is None:
        raise PayloadIDError(f"{twin} names no robot; give --robot.")
    spec = _robot(robot or twin_robot)
    rec = _read_run(spec, run, format, parse_map(map))
    rows = compare(spec, cfg, rec, {**rep.get("range", {}), **rep.get("range_clock", {})}, seed=seed)
    told = [r for r in rows if r["ok"] is not None]
    passed = sum(r["ok"] for r in told)
    close = sum(bool(r["within_25pct"]) for r in told)
    if as_json:
        print(json.dumps({"run": str(run), "twin": str(twin), "robot": spec.name, "rows": rows, "passed": passed,
                          "within_25pct": close, "compared": len(told)}))
        return
    table = Table(title=f"{run.name}: real vs twin: {passed} of {len(told)} pass ({close} within 25 % of the real "
                        f"value, {passed - close} more inside the fitted runs' range)")
    for col in ("statistic", "joint", "real", "twin", "fitted runs", "unit", "ok"):
        table.add_column(col)
    for r in rows:
        rg = "" if r["run_range"] is None else f"{r['run_range'][0]:.4g} - {r['run_range'][1]:.4g}"
        table.add_row(r["what"], "" if r["joint"] is None else str(r["joint"]),
                      "n/a" if r["real"] is None else f"{r['real']:.4g}", "n/a" if r["twin"] is None else f"{r['twin']:.4g}",
                      rg, r["unit"], {True: "yes", False: "NO", None: "-"}[r["ok"]])
    console.print(table)


from payloadid.neural.config import SIM2REAL_COM_SPREAD, TrainConfig as _T, size_help  # noqa: E402  (no torch: options' defaults)


def _labelled_runs(spec, data: Path, format, mapping):
    """A payloadid dataset (index.parquet with masses) or a folder of recordings with labels.csv."""
    from payloadid.recording.dataset import INDEX, Dataset

    if not data.is_dir():
        raise PayloadIDError(f"--data {data} is not a folder.")
    if (data / INDEX).is_file():
        ds = Dataset(data)
        if "mass" not in ds.index.columns:
            raise PayloadIDError(f"{data / INDEX} has no mass column.")
        files = [data / f for f in ds.index["file"]]
        masses = [0.0 if m != m else float(m) for m in ds.index["mass"]]  # NaN: no payload
        axes = [f"com_{a}" for a in "xyz"]
        coms = ([tuple(float(v) for v in row) for row in ds.index[axes].to_numpy()]
                if set(axes) <= set(ds.index.columns) else [None] * len(files))
    elif (data / "labels.csv").is_file():
        from payloadid.neural.data import read_labels

        rows = read_labels(data)
        files, masses, coms = [r[0] for r in rows], [r[1] for r in rows], [r[2] for r in rows]
    else:
        raise PayloadIDError(f"--data {data} holds neither a dataset ({INDEX}) nor labels.csv.")
    return [_read_run(spec, f, format, mapping) for f in files], masses, files, coms


def _best_epoch(s: dict) -> str:
    """Where training's best validation loss was: a physics model whose start won is its least squares."""
    k = s.get("best_epoch")
    if k is None:
        return ""
    if k == 0:  # an epoch may have scored lower on average, but not on the held-out runs by more than their spread
        return " before any epoch (the untrained least squares; no epoch beat it clearly on the held-out runs)"
    return f" at epoch {k}"


def _held(summary: dict) -> str:
    """The loads held out, when whole loads are."""
    if summary.get("validation") != "loads" or not summary.get("validation_masses_kg"):
        return ""
    return ": " + ", ".join(f"{m:g}" for m in summary["validation_masses_kg"]) + " kg"


MODEL_HELP = ("physics_fno | fno | fno_ffnn | fno_ffnn_vk (variable K: one fno_ffnn per K of 4-24, chosen per load "
              "range; --modes gives the coarse one) | fada_fno | fada_fno_cnn | ffnn | fcn | pinn")


@app.command()
def train(
    robot: str = typer.Option(..., help="catalog name or a URDF / MJCF file"),
    data: Path = typer.Option(..., help="a payloadid dataset folder, or a folder of recordings with labels.csv "
                                        "(file,mass_kg)"),
    out: Path = typer.Option(..., help="checkpoint to write (.pt); the loss curve goes beside it (.loss.png)"),
    model: str = typer.Option(_T.model, help=MODEL_HELP),
    signals: str = typer.Option(_T.signals, help="auto | 3 | 6 | 9 signals per joint (seed 2 Table 5)"),
    epochs: int = typer.Option(_T.epochs),
    seed: int = typer.Option(_T.seed),
    width: Optional[int] = typer.Option(_T.width, help=f"channels inside the network [default: {size_help('width')}]"),
    modes: Optional[int] = typer.Option(_T.modes, help=f"Fourier modes kept, K [default: {size_help('modes')}]"),
    layers: Optional[int] = typer.Option(_T.layers, help=f"Fourier layers [default: {size_help('layers')}]"),
    window: int = typer.Option(_T.window, help="samples per window"),
    hop: int = typer.Option(_T.hop, help="samples between training windows"),
    lr: float = typer.Option(_T.lr, help="Adam learning rate"),
    batch: int = typer.Option(_T.batch),
    patience: int = typer.Option(_T.patience, help="epochs without a better validation loss before stopping"),
    validation: str = typer.Option(_T.validation, help="held out for early stopping and the std's scale: loads "
                                                       "(every run of some loads inside the range) | recordings "
                                                       "(runs at random)"),
    format: Optional[str] = typer.Option(None, help="reader format for the files (default: detected)"),
    map: Optional[str] = MAP_OPTION,
):
    """Train a network on runs of one trajectory with known payloads; every run is aligned to
    the first, and about a fifth of the recordings (never samples of one; by default every run
    of some loads inside the range) is held out."""
    from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

    from payloadid.neural import ESTIMATORS, TrainConfig, payload_com_warning
    from payloadid.plots import plot_losses

    if model not in ESTIMATORS:
        raise PayloadIDError(f"unknown --model {model!r}; choose one of {', '.join(ESTIMATORS)}.")
    writable(out, "--out")
    TrainConfig(model=model, signals=signals, width=width, modes=modes, layers=layers, window=window, hop=hop,
                epochs=epochs, lr=lr, batch=batch, patience=patience, seed=seed, validation=validation)
    spec = _robot(robot)
    recs, masses, _, coms = _labelled_runs(spec, data, format, parse_map(map))
    est = ESTIMATORS[model](robot=spec.name, signals=signals, width=width, modes=modes, layers=layers, window=window,
                            hop=hop, epochs=epochs, lr=lr, batch=batch, patience=patience, seed=seed,
                            validation=validation)
    with Progress(TextColumn("{task.description}"), BarColumn(), TextColumn("{task.fields[loss]}"),
                  TimeElapsedColumn(), console=console) as bar:
        task = bar.add_task(f"train {model}", total=epochs, loss="")
        est.fit(recs, masses, progress=lambda e, tr, va: bar.update(task, completed=e,
                                                                    loss=f"train {tr:.3g} val {va:.3g}"),
                coms=coms)
    est.save(out)
    curve = out.with_suffix(".loss.png")
    plot_losses(est.history_, curve, f"{model} on {len(recs)} runs of {spec.name}")
    s = est.summary_
    console.print(f"{model}: {s['recordings']} runs ({s['train_recordings']} training, {s['validation_recordings']} "
                  f"held out{_held(s)}), {s['channels']} channels ({len(s['signals'])} signals), {s['windows_per_recording']} "
                  f"windows a run, {s['epochs_run']} epochs in {s['train_time_s']:.0f} s; best validation MSE "
                  f"{s['best_val_mse']:.3g} (normalised){_best_epoch(s)}, std scale {s['std_scale']:.3g}"
                  + (f" (calibrated on {s['std_calibrated_on']})" if s.get("std_calibrated_on") else "")
                  + ("" if "output_fit" not in s else
                     f"; mass read as {s['output_fit'][0] * 1e3:+.1f} g + {s['output_fit'][1]:.4f} x the output"))
    if "least_squares" in s:  # physics_fno: what its least squares chose on the training runs
        ls, press = s["least_squares"], s["least_squares"]["press_kg"]
        console.print(f"least squares: {'an offset a joint' if ls['offset'] else 'no offset'} (the training runs "
                      f"left out one at a time: {press['with offset'] * 1e3:.1f} g RMS with an offset, "
                      f"{press['without'] * 1e3:.1f} g without)")
    if "braking_ratios_read" in s:
        console.print("torque per ampere where the current brakes, x the driving one (the training runs' own): "
                      + ", ".join(f"{b:.3f}" for b in s["braking_ratios_read"]))
    if "best_k" in s:  # variable K: the sweep's choice
        parts = [f"{lo}-{hi} kg: K {k}" for lo, hi, k in zip(["min", *s["edges_kg"]], [*s["edges_kg"], "max"],
                                                               s["best_k"])]
        console.print(f"variable K from the held-out runs (coarse K {s['coarse_k']}): " + "; ".join(parts))
    for w in payload_com_warning(s, model):
        console.print(f"warning: {w}")
    console.print(f"wrote {out} and {curve}")


@app.command()
def predict(
    runs: list[Path] = typer.Argument(..., help="recordings of the trajectory the model was trained on"),
    model: Path = typer.Option(..., "--model", help="checkpoint from payloadid train"),
    robot: Optional[str] = typer.Option(None, help="check the checkpoint is for this robot"),
    reference: Optional[Path] = typer.Option(None, "--reference", help="an unloaded run of the robot the runs come "
                                             "from: physics_fno's torque difference is taken against it (default: the "
                                             "one in the checkpoint), and every network's std carries how far its drive "
                                             "is from the training one"),
    calibration: Optional[Path] = typer.Option(None, help="calibration of the robot the runs come from (payloadid "
                                                          "calibrate): its currents are read on the training data's "
                                                          "drive scale"),
    known: Optional[Path] = typer.Option(None, help="a run of known mass (--known-mass) on the robot the runs come "
                                                    "from, read as the runs are (through --calibration, against "
                                                    "--reference): every mass is multiplied by its known mass over "
                                                    "the network's reading of it"),
    known_mass: Optional[float] = typer.Option(None, help="kg, the mass the --known run carries"),
    as_json: bool = typer.Option(False, "--json", help="one JSON object a line per file"),
    format: Optional[str] = typer.Option(None, help="reader format (default: detected)"),
    map: Optional[str] = MAP_OPTION,
):
    """Identify the payload of each run with a trained network."""
    from payloadid.neural import NeuralEstimator
    from payloadid.recording import read_recording

    est = NeuralEstimator.load(model)
    if robot is not None and est.robot_ and robot != est.robot_:
        raise PayloadIDError(f"{model} was trained on robot {est.robot_!r}, not {robot!r}.")
    spec = _robot(est.robot_ or robot) if (est.robot_ or robot) else None
    mapping = parse_map(map)

    def read(p):  # every file predict reads: the runs, --reference and --known alike
        return _read_run(spec, p, format, mapping) if spec is not None else read_recording(p, format=format,
                                                                                            mapping=mapping)

    recs = [read(p) for p in runs]
    ref = read(reference) if reference is not None else None
    _check_known(known, known_mass)
    if calibration is not None:
        est.use_calibration(calibration)
    if known is not None:
        est.read_known(read(known), known_mass, unloaded=ref)
    results = est.predict(recs, names=runs, unloaded=ref)
    if as_json:
        for r in results:
            print(json.dumps(r))
        return
    table = Table(title=f"payloads by {est.model_name} ({model.name})")
    for col in ("file", "mass kg", "std kg", "warnings"):
        table.add_column(col)
    for r in results:
        table.add_row(Path(r["file"]).name, f"{r['mass_kg']:.4f}", f"{r['mass_std_kg']:.4f}", "; ".join(r["warnings"]))
    console.print(table)


@app.command()
def export(model: Path = typer.Option(..., "--model", help="checkpoint from payloadid train"),
           onnx: Path = typer.Option(..., "--onnx", help="ONNX file to write"),
           run_outputs: bool = typer.Option(False, "--run-outputs",
                                            help="also run_mass and run_mass_std: the batch read as one run's "
                                                 "windows, as predict reads a run (one window costs more)")):
    """Export a trained network to ONNX: input x (batch, channels, time), outputs mass and
    mass_std in kg a window (with --run-outputs also run_mass and run_mass_std of the batch
    read as one run's windows, as predict reads a run); checks ONNX Runtime against PyTorch."""
    from payloadid.neural import NeuralEstimator

    writable(onnx, "--onnx")
    est = NeuralEstimator.load(model)
    diff = est.export_onnx(onnx, run_outputs=run_outputs)
    run = (f", run_mass and run_mass_std (kg) of the batch as one run's windows every {est.window_.predict_hop} "
           "samples" if run_outputs else "")
    console.print(f"wrote {onnx}: input x (batch, {est.channels_}, {est.window_.length}), channels "
                  f"{', '.join(est._channel_names()[:3])}, ... in the units of the recordings; outputs mass and "
                  f"mass_std (kg) a window{run}; ONNX Runtime vs PyTorch: largest difference {diff:.2g} kg")


@app.command()
def sim2real(
    robot: str = typer.Option(..., help="catalog name"),
    twin: Path = typer.Option(..., help="twin file from payloadid fit-twin"),
    unloaded: Path = typer.Option(..., help="the real unloaded run: its motion is what the twin runs"),
    loaded: Path = typer.Option(..., help="the real loaded run to predict"),
    calibration: Optional[Path] = typer.Option(None, help="calibration file: its torque per ampere goes into the "
                                                          "twin, and TS identifies the pair beside the network"),
    masses: str = typer.Option("0,0.5,1,1.5,2,2.5,3,3.5,4,4.5,5", help="training masses, kg, comma-separated"),
    repetitions: int = typer.Option(2, help="twin runs of each training mass"),
    com_spread: float = typer.Option(SIM2REAL_COM_SPREAD, help="m: each twin run's payload centre of mass drawn "
                                                                 "within this radius of 5 cm out from the flange"),
    model: str = typer.Option(_T.model, help=MODEL_HELP),
    epochs: int = typer.Option(_T.epochs),
    seed: int = typer.Option(_T.seed),
    start: Optional[float] = typer.Option(None, help="predict the loaded run from this time on (s, its own clock)"),
    stop: Optional[float] = typer.Option(None, help="predict the loaded run up to this time (s, its own clock)"),
    out: Optional[Path] = typer.Option(None, help="keep the trained checkpoint here"),
    workers: int = typer.Option(0, help="processes for the twin runs (0: all cores)"),
    as_json: bool = typer.Option(False, "--json", help="print the prediction as predict --json does (last line)"),
    format: Optional[str] = typer.Option(None, help="reader format (default: detected)"),
):
    """Train the default network on a fitted twin running the real unloaded run's motion with
    known masses, then predict the real loaded run (nothing is fitted to it)."""
    from rich.progress import Progress

    from payloadid.identification import Calibration, TorqueSolution
    from payloadid.neural import TrainConfig
    from payloadid.neural.sim2real import sim2real as run
    from payloadid.signal import cut
    from payloadid.sim import read_twin

    _cut_range(start, stop)
    writable(out, "--out")
    in_range("--repetitions", repetitions, 1, 1000)
    in_range("--com-spread", com_spread, 0, 2, "m")
    twin_robot, cfg, _ = read_twin(twin)
    _same_robot(twin, twin_robot, robot)
    spec = _robot(robot)
    ms = _masses(masses, spec)
    cal = None
    if calibration is not None:
        cal = Calibration.read(calibration)
        cal.check_robot(spec.name, str(calibration))
    u = _read_run(spec, unloaded, format, None)
    lo = _read_run(spec, loaded, format, None)
    from payloadid.signal.align import align_pair

    lo_part, u_part = lo, u
    if start is not None or stop is not None:  # the loaded run's part, and the unloaded run's that matches it
        lag = align_pair(u, lo)[2]["lag_s"]  # loaded time = unloaded time + lag
        lo_part = cut(lo, start, stop)
        u_part = cut(u, None if start is None else max(start - lag, 0.0), None if stop is None else stop - lag)
    train_cfg = TrainConfig(model=model, epochs=epochs, seed=seed)
    with Progress(console=console, transient=as_json) as bar:
        tasks = {}

        def progress(stage, done, total):
            if stage not in tasks:
                tasks[stage] = bar.add_task(stage, total=total)
            bar.update(tasks[stage], completed=done)

        res = run(spec, cfg, u, lo_part, ms, repetitions, train_cfg, gains=None if cal is None else cal.gains,
                  braking=None if cal is None else cal.braking, workers=workers or None, progress=progress,
                  pair_unloaded=u_part, com_spread=com_spread)
    est = res.pop("estimator")
    if out is not None:
        est.save(out)
    res["file"] = str(loaded)
    if cal is not None:  # TS on the same data, for comparison
        try:
            ts = TorqueSolution(spec, calibration=cal).fit(lo_part, u_part)
            res["ts_mass_kg"], res["ts_mass_std_kg"] = ts.mass_, ts.mass_std_
        except PayloadIDError as e:
            res["ts_error"] = str(e)
    if as_json:
        print(json.dumps(res))
        return
    console.print(f"twin: {res['simulated_runs']} runs of the unloaded run's motion (spline, {res['trajectory_fit_rms_rad'] * 1e3:.3f} "
                  f"mrad RMS) in {res['simulate_s']:.0f} s; {model} trained on {', '.join(res['signals'])} in "
                  f"{res['train_s']:.0f} s")
    console.print(f"{loaded.name}: {res['mass_kg']:.4f} +- {res['mass_std_kg']:.4f} kg ({model}, trained on the twin only)"
                  + (f"; TS with the calibration: {res['ts_mass_kg']:.4f} +- {res['ts_mass_std_kg']:.4f} kg"
                     if "ts_mass_kg" in res else ""))
    for w in res["warnings"]:
        console.print(f"warning: {w}")


from payloadid.live.config import MAX_WINDOW_S, MonitorConfig  # noqa: E402  (its defaults are the options' defaults)

_MON = MonitorConfig()


def _check_source_robot(source: str, spec) -> None:
    if source.startswith("rtde://") and not spec.name.startswith("ur"):
        raise PayloadIDError(f"--source rtde:// is a UR controller; robot {spec.name} is not a UR arm.")


_LIVE = {  # the options monitor and dashboard share (defaults from MonitorConfig)
    "unloaded": lambda: typer.Option(None, help="a run of this robot without payload (any exciting motion, at the "
                                                "stream's rate): the arm's own model is fitted on it; with --model "
                                                "(physics_fno), the unloaded run of the model's trajectory"),
    "baseline": lambda: typer.Option(None, help="a baseline written by --save-baseline (instead of --unloaded)"),
    "save_baseline": lambda: typer.Option(None, help="write the baseline fitted on --unloaded here"),
    "method": lambda: typer.Option("window", help="window: weighted least squares on the sliding window against the "
                                                  "arm's model fitted on --unloaded (any motion); ts: TS on the "
                                                  "window against the matching part of --unloaded, a run of the "
                                                  "same cycle (the robot repeats one trajectory; window 4 s at "
                                                  "least)"),
    "model": lambda: typer.Option(None, help="a trained network (payloadid train) instead of --method: it estimates "
                                             "on the newest samples while the robot runs the trajectory it was "
                                             "trained on"),
    "calibration": lambda: typer.Option(None, help="calibration file from payloadid calibrate"),
    "known": lambda: typer.Option(None, help="with --model: a run of known mass (--known-mass) on this robot, read as "
                                             "the stream is (through --calibration, against --unloaded): every "
                                             "estimate is multiplied by its known mass over the model's reading of it"),
    "known_mass": lambda: typer.Option(None, help="kg, the mass the --known run carries"),
    "configured": lambda: typer.Option(None, help="the payload the controller is set to, kg (default: what the "
                                                  "source reports, if it does)"),
    "window": lambda: typer.Option(_MON.window_s, help="seconds of samples per estimate"),
    "hop": lambda: typer.Option(_MON.hop_s, help="seconds between estimates"),
    "k": lambda: typer.Option(_MON.k, help="a change is this many std beyond the current level ..."),
    "hold": lambda: typer.Option(_MON.hold_s, help="... for this many seconds"),
    "min_change": lambda: typer.Option(_MON.min_change_kg, help="kg; smaller changes are not events (default 2 % "
                                                                "of the rated payload)"),
    "retries": lambda: typer.Option(_MON.retries, help="reconnections before giving up (-1: for ever)"),
}
SOURCE_HELP = "rtde://HOST | tcp://HOST:PORT | replay:FILE[?speed=S] (S: x real time, 0: as fast as possible)"


def _live_setup(source, spec, unloaded, baseline, save_baseline, method, calibration, window, hop, k, hold,
                min_change, retries, model=None, known=None, known_mass=None):
    """Checks, the estimator's inputs, the source and the monitor's settings for monitor and
    dashboard: (source, baseline or None, config, the Monitor's other estimator arguments)."""
    from payloadid.identification import Calibration
    from payloadid.live.estimator import Baseline
    from payloadid.live.sources import open_source

    if method not in ("window", "ts"):
        raise PayloadIDError(f"--method {method!r} is not built for the monitor; use window or ts.")
    _check_known(known, known_mass)
    if known is not None and model is None:
        raise PayloadIDError("--known calibrates a --model on a run of known mass; the least squares take "
                             "--calibration.")
    net = net_unloaded = None
    if model is not None:
        from payloadid.live.network import check_model
        from payloadid.neural.estimator import NeuralEstimator

        for opt, v in (("--baseline", baseline), ("--save-baseline", save_baseline)):
            if v is not None:
                raise PayloadIDError(f"{opt} belongs to the window's least squares; a --model carries what it needs.")
        net = NeuralEstimator.load(model)
        check_model(net, spec, str(model))
        if calibration is not None:  # the stream's currents on the training drive's scale
            net.use_calibration(calibration)
        if unloaded is not None and not net.needs_unloaded:
            raise PayloadIDError(f"{model} ({net.model_name}) reads the stream alone; it takes no --unloaded.")
        net_unloaded = _read_run(spec, unloaded, None, None) if unloaded is not None else None
        if known is not None:  # after the calibration, which clears it
            net.read_known(_read_run(spec, known, None, None), known_mass, unloaded=net_unloaded)
    elif method == "ts":
        for opt, v in (("--baseline", baseline), ("--save-baseline", save_baseline)):
            if v is not None:
                raise PayloadIDError(f"{opt} belongs to --method window; ts compares with --unloaded itself.")
        if unloaded is None:
            raise PayloadIDError("--method ts needs --unloaded: a run of the robot's cycle without payload.")
    elif (unloaded is None) == (baseline is None):
        raise PayloadIDError("give one of --unloaded (a run without payload) or --baseline (a saved baseline).")
    _check_source_robot(source, spec)
    cfg = MonitorConfig(window_s=in_range("--window", window, 0, MAX_WINDOW_S, unit="s", lo_open=True),
                        hop_s=in_range("--hop", hop, 0, unit="s", lo_open=True), k=k, hold_s=hold,
                        min_change_kg=min_change, retries=retries)
    writable(save_baseline)
    src = open_source(source, spec.dof)
    if net is not None:
        return src, None, cfg, {"model": net, "unloaded": net_unloaded}
    cal = Calibration.read(calibration) if calibration is not None else None
    if method == "ts":
        if cal is not None:
            cal.check_robot(spec.name)
        return src, None, cfg, {"method": "ts", "calibration": cal, "unloaded": _read_run(spec, unloaded, None, None)}
    if baseline is not None:
        base = Baseline.read(baseline)
        if base.robot != spec.name:
            raise PayloadIDError(f"{baseline} was fitted on robot {base.robot!r}, not {spec.name!r}.")
    else:
        base = Baseline.fit(spec, _read_run(spec, unloaded, None, None), calibration=cal)
        if save_baseline is not None:
            base.write(save_baseline)
    return src, base, cfg, {}


@app.command()
def monitor(
    source: str = typer.Option(..., help=SOURCE_HELP),
    robot: str = typer.Option(..., help="catalog name or a URDF / MJCF file"),
    unloaded: Optional[Path] = _LIVE["unloaded"](),
    baseline: Optional[Path] = _LIVE["baseline"](),
    save_baseline: Optional[Path] = _LIVE["save_baseline"](),
    method: str = _LIVE["method"](),
    model: Optional[Path] = _LIVE["model"](),
    calibration: Optional[Path] = _LIVE["calibration"](),
    known: Optional[Path] = _LIVE["known"](),
    known_mass: Optional[float] = _LIVE["known_mass"](),
    configured: Optional[float] = _LIVE["configured"](),
    window: float = _LIVE["window"](),
    hop: float = _LIVE["hop"](),
    k: float = _LIVE["k"](),
    hold: float = _LIVE["hold"](),
    min_change: Optional[float] = _LIVE["min_change"](),
    retries: int = _LIVE["retries"](),
    out: Optional[Path] = typer.Option(None, help="also append the JSON lines to this file"),
    quiet: bool = typer.Option(False, help="print only events, notices and the summary"),
    drive: Optional[Path] = DRIVE_OPTION,
):
    """Watch what the robot carries: one JSON line per estimate (time, mass, std, configured,
    excitation, event); Ctrl-C or the end of the stream prints a summary."""
    from payloadid.live.monitor import Monitor

    spec = _robot(robot, drive)
    in_range("--configured", configured, 0, unit="kg")
    writable(out)
    src, base, cfg, how = _live_setup(source, spec, unloaded, baseline, save_baseline, method, calibration, window,
                                      hop, k, hold, min_change, retries, model, known, known_mass)
    sink = out.open("a") if out is not None else None

    def emit(rec: dict) -> None:
        line = json.dumps(rec)
        if sink is not None:
            sink.write(line + "\n")
            sink.flush()
        if "notice" in rec or "warning" in rec:
            print(line, file=sys.stderr, flush=True)
        elif not quiet or rec.get("event"):
            print(line, flush=True)

    mon = Monitor(src, spec, base, cfg, None if configured is None else (configured, (0.0, 0.0, 0.0)), emit, **how)
    try:
        stats = mon.run()
    finally:
        if sink is not None:
            sink.close()
    summary = stats.summary()
    summary.pop("messages", None)
    print(json.dumps({"summary": summary}), flush=True)
    if summary["samples"] == 0:
        raise PayloadIDError(f"{source} delivered no samples.")


@app.command()
def dashboard(
    source: Optional[str] = typer.Option(None, help=SOURCE_HELP),
    recording: Optional[Path] = typer.Option(None, help="open a recording instead of a live source: its signals and "
                                                        "its identification on the sliding window"),
    report: Optional[Path] = typer.Option(None, help="a benchmark report folder to serve at /report"),
    robot: str = typer.Option(..., help="catalog name or a URDF / MJCF file"),
    unloaded: Optional[Path] = _LIVE["unloaded"](),
    baseline: Optional[Path] = _LIVE["baseline"](),
    save_baseline: Optional[Path] = _LIVE["save_baseline"](),
    method: str = _LIVE["method"](),
    model: Optional[Path] = _LIVE["model"](),
    calibration: Optional[Path] = _LIVE["calibration"](),
    known: Optional[Path] = _LIVE["known"](),
    known_mass: Optional[float] = _LIVE["known_mass"](),
    configured: Optional[float] = _LIVE["configured"](),
    window: float = _LIVE["window"](),
    hop: float = _LIVE["hop"](),
    k: float = _LIVE["k"](),
    hold: float = _LIVE["hold"](),
    min_change: Optional[float] = _LIVE["min_change"](),
    retries: int = _LIVE["retries"](),
    host: str = typer.Option("127.0.0.1", help="address to serve the page on"),
    port: int = typer.Option(8765, help="port of the page"),
    allow_remote: bool = typer.Option(False, help="allow an address other than this machine's loopback"),
    drive: Optional[Path] = DRIVE_OPTION,
):
    """A local web page that shows, live, the payload the robot carries against the one it was
    told, how sure that is, the events and the stream's health. Read-only."""
    from payloadid.live.dashboard import DashboardState, check_bind, make_app, serve
    from payloadid.live.monitor import Monitor

    if (source is None) == (recording is None):
        raise PayloadIDError("give one of --source (a live stream) or --recording (a file).")
    if report is not None and not (report / "report.html").is_file():
        raise PayloadIDError(f"{report} has no report.html (write one with payloadid benchmark).")
    check_bind(host, port, allow_remote)
    if host not in ("127.0.0.1", "localhost", "::1"):
        print(f"warning: the dashboard is served on {host}: anyone who can reach port {port} sees the robot's data.",
              file=sys.stderr)
    spec = _robot(robot, drive)
    in_range("--configured", configured, 0, unit="kg")
    source = source or f"replay:{recording}"
    src, base, cfg, how = _live_setup(source, spec, unloaded, baseline, save_baseline, method, calibration, window,
                                      hop, k, hold, min_change, retries, model, known, known_mass)
    def windowed(window_s):  # what the page says of the estimator
        return f"{method} ({window_s:g} s, hop {cfg.hop_s:g} s)"

    what = f"{how['model'].model_name} network {model.name} (hop {cfg.hop_s:g} s)" if "model" in how else \
        windowed(cfg.window_s)
    state = DashboardState({"robot": spec.name, "source": source, "method": what}, window_s=cfg.window_s,
                           hop_s=cfg.hop_s)
    def on_block(b):  # the page shows the window the estimator uses (TS's and a network's are longer)
        if mon.estimator is not None and state.window_s != mon.estimator.window_s:
            state.window_s = mon.estimator.window_s
            if "model" not in how:
                state.info["method"] = windowed(state.window_s)
        state.on_block(b)

    mon = Monitor(src, spec, base, cfg, None if configured is None else (configured, (0.0, 0.0, 0.0)),
                  state.on_record, on_block, **how)
    state.stats = mon.stats

    def watch():
        try:
            mon.run()
        except PayloadIDError as e:
            state.on_record({"notice": "error", "why": str(e)})
            print(f"error: {e}", file=sys.stderr, flush=True)
        finally:
            state.ended()

    import threading

    threading.Thread(target=watch, daemon=True).start()
    print(f"dashboard on http://{host}:{port}/ ({source}); Ctrl-C stops", flush=True)
    try:
        serve(make_app(state, report), host, port)
    finally:
        mon.stop()


def _serve(kind: str, replay: Path, host: str, port: int, speed: float, loop: bool, configured):
    from payloadid.live.servers import RtdeReplayServer, TcpReplayServer
    from payloadid.recording import read_recording

    in_range("--configured", configured, 0, unit="kg")
    in_range("--speed", speed, 0, lo_open=True)
    rec = read_recording(replay)
    if configured is not None:
        rec.meta["configured_payload"] = {"mass_kg": configured, "com_m": [0.0, 0.0, 0.0]}
    cls = RtdeReplayServer if kind == "rtde" else TcpReplayServer
    srv = cls(rec, host=host, port=port, speed=speed, loop=loop)
    print(f"serving {replay} ({rec.n_samples} samples at {rec.rate:.4g} Hz) as {kind} on {srv.host}:{srv.port}; "
          "Ctrl-C stops", flush=True)
    try:
        srv.serve()
    except KeyboardInterrupt:
        pass
    finally:
        srv.stop()
    print(f"served {srv.sent} samples to {srv.connections} connection(s)", flush=True)


@app.command("serve-rtde")
def serve_rtde(
    replay: Path = typer.Option(..., help="a recording of a UR robot to serve"),
    host: str = typer.Option("127.0.0.1", help="address to bind (127.0.0.1: this machine only)"),
    port: int = typer.Option(30004, help="TCP port (the ur_rtde client connects to 30004)"),
    speed: float = typer.Option(1.0, help="x real time"),
    loop: bool = typer.Option(False, help="start the recording again at its end"),
    configured: Optional[float] = typer.Option(None, help="the payload to report as configured, kg (default: the "
                                                          "recording's, else 0)"),
):
    """A loopback RTDE server that plays a recording to the ur_rtde client, so the monitor can
    be tried without a robot."""
    _serve("rtde", replay, host, port, speed, loop, configured)


@app.command("serve-tcp")
def serve_tcp(
    replay: Path = typer.Option(..., help="a recording to serve"),
    host: str = typer.Option("127.0.0.1", help="address to bind"),
    port: int = typer.Option(30010, help="TCP port"),
    speed: float = typer.Option(1.0, help="x real time"),
    loop: bool = typer.Option(False, help="start the recording again at its end"),
    configured: Optional[float] = typer.Option(None, help="the payload to report as configured, kg"),
):
    """Serve a recording as the TCP line stream of docs/LIVE.md (one JSON sample a line)."""
    _serve("tcp", replay, host, port, speed, loop, configured)


@app.command()
def inspect(file: Path = typer.Argument(..., help="a recording, a dataset folder or its index.parquet, or a "
                                                  "trajectory CSV from excite"),
            format: Optional[str] = typer.Option(None, help="override detection"),
            map: Optional[str] = MAP_OPTION):
    """Print what was read from a recording: rate, duration, signals, gaps, problems."""
    from payloadid.recording import describe, read_recording
    from payloadid.recording.dataset import INDEX, Dataset

    if file.is_dir() or file.name == INDEX:
        ds = Dataset(file if file.is_dir() else file.parent)
        df = ds.index
        print(f"dataset: {ds.folder} ({len(df)} recordings)")
        for col in ("robot", "scenario"):
            if col in df.columns:
                print(f"{col}: " + ", ".join(f"{k} ({v})" for k, v in df[col].value_counts().items()))
        if "mass" in df.columns and df["mass"].notna().any():
            print(f"payload masses: {df['mass'].min():g} to {df['mass'].max():g} kg, "
                  f"{df['mass'].nunique()} distinct")
        return
    if not file.exists():
        raise PayloadIDError(f"{file} does not exist.")
    suffix = file.suffix.lower()
    if suffix in (".urdf", ".xml", ".mjcf"):
        raise PayloadIDError(f"{file} is a robot description, not a recording; give it to --robot.")
    if suffix in (".json", ".script"):
        raise PayloadIDError(f"{file} is not a recording (a {suffix[1:]} file); inspect reads recordings, "
                             "datasets and trajectory CSVs.")
    if format is None and _is_trajectory_csv(file):
        t = np.loadtxt(file, delimiter=",", skiprows=1, ndmin=2)
        nv = (t.shape[1] - 1) // 3
        print(f"trajectory CSV from payloadid excite: {t.shape[0]} samples, {nv} joints, "
              f"{t[-1, 0] - t[0, 0]:.3f} s; largest |qd| {np.abs(t[:, 1 + nv:1 + 2 * nv]).max():.3f} rad/s "
              "(a commanded path, not a recording)")
        return
    for line in describe(read_recording(file, format=format, mapping=parse_map(map))):
        print(line)


def _is_trajectory_csv(path: Path) -> bool:
    try:
        with open(path, "rb") as f:
            head = f.readline(4096).decode("utf-8", "replace")
    except OSError:
        return False
    return head.startswith("t,q_")


def _click_exception():
    """click's base exception as typer ships it (vendored in new typer, click itself in old)."""
    return next(c for c in typer.BadParameter.__mro__ if c.__name__ == "ClickException")


def main(argv=None):
    args = list(sys.argv[1:] if argv is None else argv)
    debug = "--debug" in args
    command = next((a for a in args if not a.startswith("-")), "payloadid")
    click_error = _click_exception()
    try:
        rv = app(args=args, standalone_mode=False, prog_name="payloadid")
    except PayloadIDError as e:
        print(f"error: {e}", file=sys.stderr)
        sys.exit(2)
    except click_error as e:  # usage errors: typer's usage line and message, exit 2
        e.show()
        sys.exit(e.exit_code)
    except (typer.Abort, KeyboardInterrupt):
        print("aborted", file=sys.stderr)
        sys.exit(130)
    except typer.Exit as e:
        sys.exit(e.exit_code)
    except Exception as e:
        if debug:
            raise
        msg = str(e).splitlines()[0] if str(e) else ""
        print(f"error: payloadid {command} failed unexpectedly ({type(e).__name__}{': ' + msg if msg else ''}); "
              "run with --debug for the traceback.", file=sys.stderr)
        sys.exit(1)
    sys.exit(rv if isinstance(rv, int) else 0)


if __name__ == "__main__":
    main()
