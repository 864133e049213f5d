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

app = typer.Typer(add_completion=False, no_args_is_help=True, help="Identify the payload a robot carries.")
console = Console(width=140)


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
            reciprocating=False):
    from payloadid.dynamics import Dynamics
    from payloadid.excitation import ExcitationConfig, design_excitation
    from payloadid.robots import resolve_robot

    spec = resolve_robot(robot)
    cfg = ExcitationConfig(harmonics=harmonics, duration=duration, periods=periods, span=span,
                           velocity_scale=velocity_scale, seed=seed, criterion=criterion, maxiter=maxiter,
                           reciprocating=reciprocating)
    dyn = Dynamics(spec)
    t0 = time.perf_counter()
    res = design_excitation(dyn, cfg)
    return spec, dyn, res, time.perf_counter() - t0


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
):
    """Design an optimal Fourier excitation and export it."""
    from payloadid.excitation import check_limits, write_csv, write_urscript

    if mode not in ("servoj", "movej"):
        raise PayloadIDError(f"--mode must be 'servoj' or 'movej', got {mode!r}.")
    spec, dyn, res, secs = _design(robot, harmonics, duration, periods, span, velocity_scale, seed, criterion, maxiter,
                                   reciprocating)
    problems = check_limits(spec, res.trajectory)
    console.print(f"{spec.title}: condition number {res.cond_initial:.1f} (initial) -> {res.cond:.2f} (optimised), "
                  f"{res.iterations} iterations, {secs:.1f} s; limits at 1 kHz: {'ok' if not problems else problems}")
    if csv:
        write_csv(csv, spec, res.trajectory, rate or spec.sample_rate)
        console.print(f"wrote {csv}")
    if urscript:
        write_urscript(urscript, spec, res.trajectory, mode)
        console.print(f"wrote {urscript}")
    if save:
        save.write_text(json.dumps({"robot": spec.name, **res.trajectory.to_dict()}, indent=1))
        console.print(f"wrote {save}")


@app.command()
def demo(robot: str = typer.Option("ur5", help="catalog name or a URDF / MJCF file"),
         maxiter: int = typer.Option(60, help="optimiser iterations (the full design uses 150)"),
         mass: float = typer.Option(2.5, help="the 'unknown' payload carried in the demo, kg"),
         seed: int = typer.Option(0, help="seed of the twin's true robot and noise")):
    """The main job on a built-in default: design an excitation, run it on the digital twin
    (every effect on) without a payload, with a 1 kg reference and with an unknown payload,
    calibrate on the reference, identify the unknown by TS, GP and PD."""
    from payloadid.dynamics import base_parameters, full_regressor, stack
    from payloadid.identification import METHODS, calibrate
    from payloadid.identification.crlb import crlb_difference, twin_current_std
    from payloadid.sim import Twin, TwinConfig, payload_link
    from payloadid.vendors import emit

    spec, dyn, res, secs = _design(robot, 5, 19.2, 2, 1.2, 0.8, 0, "payload", maxiter)
    t, q, qd, qdd = res.trajectory.sample(spec.sample_rate)
    wp = stack(dyn.payload_regressor(q, qd, qdd))
    bp = base_parameters(dyn)
    wb = bp.reduce(stack(full_regressor(dyn, q, qd, qdd)))
    console.print(f"[bold]{spec.title}[/bold] ({'approximate' if spec.approximate else 'published'} figures)")
    console.print(f"excitation: K={res.trajectory.harmonics} harmonics, {len(t)} samples at {spec.sample_rate:g} Hz "
                  f"({res.trajectory.duration:g} s), designed in {secs:.1f} s")
    console.print(f"payload regressor: condition number {res.cond_initial:.1f} (initial guess) -> {res.cond:.2f} "
                  f"(optimised), rank {np.linalg.matrix_rank(wp)} of 10")
    console.print(f"base parameters: {bp.rank} of {bp.n_params} (links + rotor inertia), rank on this trajectory "
                  f"{np.linalg.matrix_rank(wb)}, condition number {np.linalg.cond(wb):.3g}")
    cfg = TwinConfig()
    twin = Twin(spec, cfg, seed=seed)
    truth = payload_link(mass, com=(0.02, -0.01, 0.08))
    t0 = time.perf_counter()
    u = twin.run(res.trajectory, None, run=0, scenario="demo")
    ref = twin.run(res.trajectory, payload_link(1.0, com=(0.0, 0.0, 0.05)), run=1, scenario="demo")
    lo = twin.run(res.trajectory, truth, run=2, scenario="demo")
    console.print(f"digital twin (true robot: links perturbed, drive, friction, noise, tracking): 3 runs in "
                  f"{time.perf_counter() - t0:.1f} s")
    cal = calibrate(spec, u, ref, 1.0)
    console.print("calibration on the 1 kg reference: gain scales " + ", ".join(f"{x:.3f}" for x in cal.scales))
    table = Table()
    for col in ("method", "gains", "mass kg", "error g", "std g", "COM mm", "inertia", "time ms"):
        table.add_column(col)
    best = None
    for name, cls in METHODS.items():
        for label, c in (("nominal", None), ("calibrated", cal)):
            est = cls(spec, calibration=c)
            t0 = time.perf_counter()
            est.fit(lo, u)
            ms = (time.perf_counter() - t0) * 1e3
            com = ", ".join(f"{x * 1e3:.1f}" for x in est.com_)
            table.add_row(name.upper(), label, f"{est.mass_:.4f}", f"{(est.mass_ - mass) * 1e3:+.1f}",
                          f"{est.mass_std_ * 1e3:.1f}", com, "yes" if est.inertia_ is not None else "no", f"{ms:.0f}")
            if name == "ts" and c is not None:
                best = est
    bound = np.sqrt(crlb_difference(spec, lo, twin_current_std(cfg.to_dict()), spec.torque_per_amp(),
                                    cols=best.identified_, unloaded=u)[0, 0])
    table.title = f"payload {mass:g} kg at COM (20, -10, 80) mm; Cramer-Rao bound on the mass {bound * 1e3:.2f} g"
    console.print(table)
    console.print("for the controller (TS, calibrated): " + emit("urscript", best.mass_, best.com_, best.inertia_))


def _read_pair(robot: str, unloaded: Path, loaded: Path, format: Optional[str]):
    from payloadid.recording import read_recording
    from payloadid.robots import resolve_robot

    spec = resolve_robot(robot)
    recs = []
    for path in (unloaded, loaded):
        rec = read_recording(path, format=format)
        made_on = rec.meta.get("robot")
        if made_on and made_on != spec.name:
            raise PayloadIDError(f"{path} was recorded on robot {made_on!r}, not {spec.name!r}.")
        if rec.dof != spec.dof:
            raise PayloadIDError(f"{path} has {rec.dof} joints; robot {spec.name} has {spec.dof}.")
        recs.append(rec)
    return spec, recs[0], recs[1]


def _signal_config(filter: str, cutoff: float, trim: float):
    from payloadid.signal import SignalConfig

    return SignalConfig(filter=filter, cutoff=cutoff, trim=trim)


@app.command()
def calibrate(
    robot: str = typer.Option(..., help="catalog name or a URDF / MJCF file"),
    unloaded: Path = typer.Option(..., help="run without the reference mass"),
    loaded: Path = typer.Option(..., help="the same trajectory carrying the reference mass"),
    mass: float = typer.Option(..., help="reference mass, kg"),
    out: Path = typer.Option(..., help="calibration file to write (JSON)"),
    format: Optional[str] = typer.Option(None, help="reader format for both files (default: detected)"),
    filter: str = typer.Option("butterworth", help="butterworth | moving_average | rloess | none"),
    cutoff: float = typer.Option(10.0, help="low-pass cut-off, Hz"),
    trim: float = typer.Option(0.5, help="seconds dropped at each end"),
    per_joint_tol: float = typer.Option(0.02, help="keep a joint's own scale when its relative std is below this"),
    inertia: str = typer.Option("mass_com", help="reference body: mass_com | full | point (mass at the flange)"),
):
    """Estimate the current-to-torque gain correction from a known reference mass."""
    from payloadid.identification import calibrate as run_calibration
    from payloadid.identification.calibration import file_sha256

    spec, u, lo = _read_pair(robot, unloaded, loaded, format)
    hashes = {"unloaded": file_sha256(unloaded), "loaded": file_sha256(loaded)}
    cal = run_calibration(spec, u, lo, mass, _signal_config(filter, cutoff, trim), per_joint_tol=per_joint_tol,
                          sources=hashes, inertia=inertia)
    cal.write(out)
    table = Table(title=f"gain calibration, {spec.name}, reference {mass:g} kg")
    for col in ("joint", "nominal N.m/A", "scale", "std", "own scale", "calibrated N.m/A"):
        table.add_column(col)
    for j in range(spec.dof):
        table.add_row(str(j + 1), f"{cal.nominal_torque_per_amp[j]:.4f}", f"{cal.scales[j]:.4f}",
                      f"{cal.scale_std[j]:.4f}", "yes" if cal.per_joint[j] else "common", f"{cal.gains[j]:.4f}")
    console.print(table)
    for n in cal.notes:
        console.print(n)
    console.print(f"wrote {out}")


@app.command()
def identify(
    robot: str = typer.Option(..., help="catalog name or a URDF / MJCF file"),
    unloaded: Path = typer.Option(..., help="run without the payload"),
    loaded: Path = typer.Option(..., help="the same trajectory carrying the payload"),
    calibration: Optional[Path] = typer.Option(None, help="calibration file from payloadid calibrate"),
    gains: Optional[str] = typer.Option(None, help="torque per ampere of each joint, N.m/A, comma-separated "
                                                    "(instead of a calibration)"),
    method: str = typer.Option("ts", help="ts | gp | pd"),
    as_json: bool = typer.Option(False, "--json", help="print one JSON object"),
    emit: Optional[str] = typer.Option(None, help="urscript | kuka | abb: print the controller's payload line"),
    format: Optional[str] = typer.Option(None, help="reader format for both files (default: detected)"),
    inertia: str = typer.Option("auto", help="auto | full | mass_com"),
    filter: str = typer.Option("butterworth", help="butterworth | moving_average | rloess | none"),
    cutoff: float = typer.Option(10.0, help="low-pass cut-off, Hz"),
    trim: float = typer.Option(0.5, help="seconds dropped at each end"),
):
    """Identify the payload from an unloaded and a loaded run of one trajectory."""
    from payloadid.identification import METHODS, Calibration
    from payloadid.vendors import EMITTERS, emit as emit_line

    if method not in METHODS:
        raise PayloadIDError(f"unknown --method {method!r}; choose one of {', '.join(METHODS)}.")
    if emit is not None and emit not in EMITTERS:
        raise PayloadIDError(f"unknown --emit {emit!r}; choose one of {', '.join(EMITTERS)}.")
    spec, u, lo = _read_pair(robot, unloaded, loaded, format)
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
    est = METHODS[method](spec, inertia=inertia, signal=_signal_config(filter, cutoff, trim), calibration=cal,
                          gains=g)
    t0 = time.perf_counter()
    est.fit(lo, u)
    secs = time.perf_counter() - t0
    res = est.result()
    res["fit_time_s"] = secs
    if emit:
        res["emit"] = emit_line(emit, est.mass_, est.com_, est.inertia_)
    if as_json:
        print(json.dumps(res))
        return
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
    for w in est.warnings_:
        console.print(f"warning: {w}")
    if emit:
        print(res["emit"])


@app.command()
def simulate(
    protocol: str = typer.Argument(..., help="protocol name (see --list) "),
    out: Path = typer.Option(Path("data/sim"), help="output folder"),
    seed: int = typer.Option(0),
    config: Optional[Path] = typer.Option(None, help="JSON file of twin settings (TwinConfig fields)"),
    full: bool = typer.Option(False, help="the seeds' full sizes instead of the small defaults"),
    workers: int = typer.Option(0, help="processes (0: all cores)"),
    limit: Optional[int] = typer.Option(None, help="only the first N recordings"),
):
    """Make a dataset of twin recordings from a named protocol."""
    from rich.progress import Progress

    from payloadid.sim import PROTOCOLS, load_config, protocol_runs
    from payloadid.sim import simulate as run_sim

    if protocol not in PROTOCOLS:
        raise PayloadIDError(f"unknown protocol {protocol!r}; known: {', '.join(PROTOCOLS)}.")
    proto = PROTOCOLS[protocol]
    cfg = load_config(config) if config else None
    n = len(protocol_runs(proto, full)[:limit])
    with Progress(console=console) as bar:
        task = bar.add_task(f"{protocol}: {n} recordings", total=n)
        rows = run_sim(proto, out, seed=seed, cfg=cfg, full=full, workers=workers or None, limit=limit,
                       progress=lambda k=1: bar.advance(task, k))
    console.print(f"wrote {len(rows)} recordings and index.parquet to {out}")


@app.command()
def inspect(file: Path = typer.Argument(...), format: Optional[str] = typer.Option(None, help="override detection")):
    """Print what was read from a recording: rate, duration, signals, gaps, problems."""
    from payloadid.recording import describe, read_recording

    for line in describe(read_recording(file, format=format)):
        print(line)


def main(argv=None):
    try:
        app(args=argv, standalone_mode=False)
    except PayloadIDError as e:
        print(f"error: {e}", file=sys.stderr)
        sys.exit(2)
    except (typer.Abort, KeyboardInterrupt):
        print("aborted", file=sys.stderr)
        sys.exit(130)
    except Exception as e:  # click usage errors carry their own exit code
        import click

        if isinstance(e, click.exceptions.ClickException):
            e.show()
            sys.exit(e.exit_code)
        raise


if __name__ == "__main__":
    main()
