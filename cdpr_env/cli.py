"""``cdpr-sim``: command line of the simulator.

Errors are reported as one line on stderr with a non-zero exit status.
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from cdpr_env._core import CdprError, InvalidParameterError
from cdpr_env.simulation import CONTROLLERS, OPEN_LOOP, PAPER_ROBOT


class _Parser(argparse.ArgumentParser):
    def error(self, message: str):  # one line, no usage dump
        self.exit(2, f"{self.prog}: error: {message}\n")


def _parse_set(items: list[str]) -> list[tuple[str, list[float]]]:
    pairs = []
    for item in items:
        name, sep, value = item.partition("=")
        if not sep or not name:
            raise InvalidParameterError(f"--set expects NAME=VALUE[,VALUE...], got '{item}'")
        try:
            values = [float(v) for v in value.split(",")]
        except ValueError:
            raise InvalidParameterError(
                f"invalid value for parameter '{name}': '{value}' is not a number list"
            ) from None
        pairs.append((name, values))
    return pairs


def _build_parser() -> argparse.ArgumentParser:
    from cdpr_env import __version__

    p = _Parser(prog="cdpr-sim", description="Elastic-cable CDPR simulator (paper mode by default).")
    p.add_argument("--version", action="version", version=f"cdpr-sim {__version__}")
    sub = p.add_subparsers(dest="command", required=True, parser_class=_Parser)
    s = sub.add_parser("simulate", help="run one controller on one case")
    s.add_argument("--case", choices=["A", "B", "S"], default=None,
                   help="A or B (planar, the default A), S (a spatial robot's reference case)")
    s.add_argument("--robot", default=None, metavar="NAME|FILE",
                   help="kntu_planar, ipanema2 or a robot file (default: paper mode's planar robot)")
    s.add_argument("--controller", choices=[*CONTROLLERS, OPEN_LOOP], default="composite",
                   help=f"the law in the loop, or {OPEN_LOOP}: hold --torques from rest at home")
    s.add_argument("--torques", type=Path, metavar="CSV",
                   help=f"{OPEN_LOOP} only: one row of drum torques (N m) per 1 ms control period, "
                        "an optional header first (default: the holding torques for --duration)")
    s.add_argument("--duration", type=float, default=20.0, help="simulated seconds (default 20)")
    s.add_argument("--stiffness", type=float, default=None, help="cable stiffness K in N/m")
    s.add_argument("--set", action="append", default=[], metavar="NAME=VALUE",
                   help="override a parameter, e.g. ctrl.Kv=300 or ctrl.Lambda=10,10,5 (repeatable)")
    s.add_argument("--trajectory", default=None,
                   choices=["case_a", "case_b", "setpoint", "circle", "lissajous", "minjerk"],
                   help="reference instead of the case's (the case still sets the default stiffness; "
                        "a robot file run through the law of any robot keeps the file's)")
    s.add_argument("--param", action="append", default=[], metavar="NAME=VALUE",
                   help="reference parameter, e.g. radius=0.1 or centre=0,0,0 (repeatable)")
    s.add_argument("--six-coordinate", action="store_true",
                   help="a spatial robot's six-coordinate --trajectory (setpoint, circle, "
                        "lissajous, minjerk): offsets x, y, z (m) and ZYX angles yaw, pitch, roll "
                        "(rad) about home, e.g. --param goal=0.1,0,0.05,0.1,0,0 --param duration=2")
    s.add_argument("--tension-method", choices=["min_norm", "closed_form", "null_shift"],
                   default=None,
                   help="a robot file's tension distribution (paper mode takes only its own, "
                        "null_shift; default min_norm: "
                        "exact minimum 2-norm; closed_form: Pott's improved closed-form method; "
                        "null_shift: the paper's shift along the null vector, m = n + 1 only)")
    s.add_argument("--csv", type=Path, help="write one row per control period")
    s.add_argument("--json", type=Path, help="write the run's metrics")
    s.add_argument("--gif", type=Path, help="a spatial robot: the run as an animated GIF (the whole run in about 5 s)")
    o = sub.add_parser("open-loop", help="hold a torque schedule on a robot's true plant")
    o.add_argument("--robot", required=True, metavar="NAME|FILE")
    o.add_argument("--torques", type=Path, metavar="CSV",
                   help="one row of drum torques (N m) per control period; "
                        "default: the holding torques for --duration")
    o.add_argument("--duration", type=float, default=1.0,
                   help="seconds of holding torques when --torques is not given")
    o.add_argument("--control-dt", type=float, default=1e-3)
    o.add_argument("--dt", type=float, default=0.0, help="RK4 step (0: automatic)")
    o.add_argument("--csv", type=Path, help="write t, the pose, tensions and drum angles per period")
    w = sub.add_parser("workspace", help="wrench-closure or wrench-feasible workspace on a grid")
    w.add_argument("--robot", required=True, metavar="NAME|FILE")
    w.add_argument("--kind", choices=["closure", "feasible"], default="closure")
    w.add_argument("--grid", default=None, metavar="X0:X1:DX,Y0:Y1:DY[,Z0:Z1:DZ]",
                   help="one start:stop:step per axis (two for a planar robot, three for a spatial one); "
                        "write --grid=-4:4:0.1,... when it starts with a minus")
    w.add_argument("--orientation", default=None, metavar="PHI|QW,QX,QY,QZ",
                   help="fixed orientation (default: the home orientation)")
    w.add_argument("--model", choices=["true", "nominal"], default="true",
                   help="the simulated plant's geometry and mass (default) or the controller's model")
    w.add_argument("--no-margins", action="store_true", help="yes/no only (much faster)")
    w.add_argument("--wrench", default=None, metavar="LO:HI,...",
                   help="feasible only: a box of external wrenches (world frame, N and N m), one "
                        "lo:hi per DOF (Fx,Fy,Mz planar; Fx,Fy,Fz,Mx,My,Mz spatial)")
    w.add_argument("--csv", type=Path, help="write x,y[,z],inside,margin per point")
    w.add_argument("--png", type=Path, help="draw the margin map (one panel per z level for a spatial robot)")
    w.add_argument("--at", default=None, metavar="X,Y[,Z]",
                   help="instead of --grid: the orientation range at this position, about each "
                        "axis (x, y, z; z only for a planar robot), in degrees")
    w.add_argument("--cloud", type=Path, metavar="PNG",
                   help="a spatial robot: draw the poses inside as a 3-D point cloud")
    x = sub.add_parser("export-mjcf", help="the robot as a MuJoCo model (MJCF) on stdout or --out")
    x.add_argument("--robot", required=True, metavar="NAME|FILE")
    x.add_argument("--timestep", type=float, default=None, help="the model's RK4 step (default 1e-4 s)")
    x.add_argument("--out", type=Path, help="write the MJCF here instead of stdout")
    pp = sub.add_parser("params", help="every parameter with its default, unit, range and meaning")
    pp.add_argument("pattern", nargs="?", default=None,
                    help="only names containing this (case-insensitive), or matching it as a glob (ctrl.*)")
    pp.add_argument("--robot", default=None, metavar="NAME|FILE",
                    help="the settings of a robot file's run (simulate --robot), with the file's values")
    sub.add_parser("bench", help="benchmarks; args after 'bench' go to it (--quick, --only, --json)",
                   add_help=False)
    r = sub.add_parser("reproduce", help="all controllers on the paper's cases, with figures")
    r.add_argument("--out", type=Path, default=Path("results"))
    r.add_argument("--case", choices=["A", "B", "all"], default="all")
    r.add_argument("--robot", default=None, metavar="NAME|FILE",
                   help="a spatial robot (ipanema2): Case S and a stiffness sweep instead of the paper's cases")
    r.add_argument("--set", action="append", default=[], metavar="NAME=VALUE",
                   help="override a parameter in every run (e.g. sim.dt=1e-4 for paper mode's 0.1 ms stepping)")
    return p


def _bench(rest: list[str]) -> int:
    from cdpr_env import bench

    return bench.main(rest)


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if argv[:1] == ["bench"]:
        return _bench(argv[1:])
    args = _build_parser().parse_args(argv)
    try:
        if args.command == "simulate":
            return _simulate(args)
        if args.command == "open-loop":
            return _open_loop(args)
        if args.command == "workspace":
            return _workspace(args)
        if args.command == "params":
            return _params(args)
        if args.command == "export-mjcf":
            return _export_mjcf(args)
        return _reproduce(args)
    except CdprError as e:
        print(f"cdpr-sim: error: {e}", file=sys.stderr)
        return 2
    except BrokenPipeError:
        # The reader went away (`| head`): stop quietly, as a Unix tool does
        # on SIGPIPE, with stdout on /dev/null so the exit's flush is silent.
        import os

        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 128 + 13
    except OSError as e:
        print(f"cdpr-sim: error: {e}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print("cdpr-sim: interrupted", file=sys.stderr)
        return 130


def _export_mjcf(args) -> int:
    from cdpr_env import mjcf
    from cdpr_env.io import write_text

    _check_outputs(out=args.out)
    xml = mjcf.to_mjcf(args.robot, mjcf.DEFAULT_TIMESTEP if args.timestep is None else args.timestep)
    if args.out:
        write_text(args.out, xml)
    else:
        sys.stdout.write(xml)
    return 0


def _check_outputs(**paths) -> None:
    """Fail on an output path (``NAME=path``, by its option's name) that
    cannot be written before any work, not after: the folder it resolves
    into must exist or be creatable (the writers create it), and writable.
    Nothing is created here."""
    import os

    for name, p in paths.items():
        if p is not None:
            _check_out_folder(Path(os.path.realpath(p)).parent, name)


def _simulate(args) -> int:
    import cdpr_env
    from cdpr_env.io import write_csv, write_json
    from cdpr_env.simulation import simulate

    _check_outputs(csv=args.csv, json=args.json, gif=args.gif)
    if args.controller == OPEN_LOOP:
        return _simulate_open_loop(args)
    if args.torques is not None:
        raise InvalidParameterError(
            f"invalid value for parameter 'torques': a torque schedule is held by the "
            f"'{OPEN_LOOP}' controller only, not by '{args.controller}'")
    spatial = (args.robot is not None
               and cdpr_env.robot_description(args.robot)["kind"] == "spatial")
    if args.gif and not spatial:
        raise InvalidParameterError(
            "invalid value for parameter 'gif': a spatial robot's run only (planar runs: "
            "cdpr_env.video.record_episode on the env)")
    case = args.case
    if case is None:
        case = "S" if spatial else "A"
    trajectory, trajectory_params = args.trajectory, dict(_parse_set(args.param))
    if args.six_coordinate:
        if not spatial or trajectory is None:
            raise InvalidParameterError(
                "invalid value for parameter 'six-coordinate': needs a spatial --robot and a "
                "--trajectory")
        # The Python API's dict form: the family's name and its parameters.
        trajectory, trajectory_params = {"name": trajectory, **trajectory_params}, None
    # A progress bar on a terminal, for runs that take more than a moment.
    bar = None
    if sys.stderr.isatty() and args.duration >= 1000.0:
        from cdpr_env.reproduce import progress_bar

        def bar(t: float) -> None:
            progress_bar(min(int(t), int(args.duration)), int(args.duration), "simulated s")

    r = simulate(case, args.controller, duration=args.duration,
                 stiffness=args.stiffness, settings=_parse_set(args.set),
                 trajectory=trajectory, trajectory_params=trajectory_params,
                 robot=args.robot, progress=bar, tension_method=args.tension_method)
    if bar is not None:
        bar(args.duration)
    metrics = r.metrics()
    if args.csv:
        if sys.stderr.isatty() and len(r.t) > 200_000:
            print(f"cdpr-sim: writing {len(r.t):,} rows to {args.csv}", file=sys.stderr, flush=True)
        write_csv(args.csv, *r.csv_rows())
    if args.json:
        write_json(args.json, metrics)
    if args.gif:
        from cdpr_env import video
        from cdpr_env.robot import RobotResult

        if not isinstance(r, RobotResult):
            raise InvalidParameterError(
                "invalid value for parameter 'gif': a spatial robot's run only (planar runs: "
                "cdpr_env.video.record_episode on the env)")
        # About 40 frames: the whole run in 5 s.
        video.animate_run(r, args.gif, fps=8, speed=min(max(args.duration / 5.0, 0.05), 100.0))
    print(json.dumps(metrics, indent=2, allow_nan=False))
    return 0


def _simulate_open_loop(args) -> int:
    """``simulate --controller open_loop``: the ``open-loop`` command's run,
    on paper mode's robot unless ``--robot`` says otherwise."""
    # What an open-loop run has no use for is refused, not ignored.
    for flag, value in (("set", args.set or None), ("trajectory", args.trajectory),
                        ("param", args.param or None), ("stiffness", args.stiffness),
                        ("tension-method", args.tension_method),
                        ("six-coordinate", args.six_coordinate or None), ("gif", args.gif),
                        ("case", args.case)):
        if value is not None:
            raise InvalidParameterError(
                f"invalid value for parameter '{flag}': the '{OPEN_LOOP}' controller holds "
                f"--torques on the robot file's plant from rest at home and takes no --{flag}")
    if args.robot is None:
        args.robot = PAPER_ROBOT
    args.control_dt, args.dt = 1e-3, 0.0
    return _open_loop(args, json_path=args.json)


def _open_loop(args, json_path: Path | None = None) -> int:
    import cdpr_env
    from cdpr_env.io import write_csv, write_json
    from cdpr_env.robot import read_torques
    from cdpr_env.simulation import _open_loop as _open_loop_run

    _check_outputs(csv=args.csv, json=json_path)
    d = cdpr_env.robot_description(args.robot)
    torques = None if args.torques is None else read_torques(args.torques, d["cables"])
    r = _open_loop_run(args.robot, torques, args.duration, control_dt=args.control_dt, dt=args.dt)
    if args.csv:
        write_csv(args.csv, *r.csv_rows())
    out = {"robot": d["name"], **r.metrics()}
    if json_path:
        write_json(json_path, out)
    print(json.dumps(out, indent=2, allow_nan=False))
    return 0


def _workspace(args) -> int:
    import cdpr_env
    from cdpr_env.io import write_csv

    def numbers(text: str, what: str) -> list[float]:
        try:
            return [float(v) for v in text.split(",")]
        except ValueError:
            raise InvalidParameterError(
                f"invalid value for parameter '{what}': {text!r} is not a number list") from None

    _check_outputs(csv=args.csv, png=args.png, cloud=args.cloud)
    if (args.grid is None) == (args.at is None):
        raise InvalidParameterError("invalid value for parameter 'grid': give exactly one of --grid and --at")
    def spans(text: str, what: str, form: str) -> list[list[float]]:
        """``A:B[:C],...`` as rows of numbers, each of ``form``'s length."""
        rows = []
        for axis in text.split(","):
            parts = axis.split(":")
            if len(parts) != form.count(":") + 1:
                raise InvalidParameterError(f"invalid value for parameter '{what}': {axis!r} is not {form}")
            rows.append(numbers(",".join(parts), what))
        return rows

    box = None if args.wrench is None else spans(args.wrench, "wrench", "lo:hi")
    if args.at is not None:
        import math

        from cdpr_env.workspace import orientation_range

        if args.csv or args.png or args.cloud:
            raise InvalidParameterError("invalid value for parameter 'at': --csv, --png and --cloud need --grid")
        at = numbers(args.at, "at")
        planar = cdpr_env.robot_description(args.robot)["kind"] == "planar"
        ranges = {ax: [math.degrees(v) for v in orientation_range(
            args.robot, args.kind, position=at, axis=ax, model=args.model, wrench=box)]
            for ax in (("z",) if planar else ("x", "y", "z"))}
        print(json.dumps({"robot": args.robot, "kind": args.kind, "model": args.model, "at": at,
                          "orientation_range_deg": {k: (None if math.isnan(v[0]) else v)
                                                    for k, v in ranges.items()}}, indent=2))
        return 0
    grid = spans(args.grid, "grid", "start:stop:step")
    o = numbers(args.orientation, "orientation") if args.orientation else None
    ws = cdpr_env.workspace(args.robot, args.kind, grid=grid, orientation=o, model=args.model,
                            margins=not args.no_margins, wrench=box)
    if args.csv:
        write_csv(args.csv, *ws.csv_rows())
    if args.png:
        if args.no_margins:
            raise InvalidParameterError("invalid value for parameter 'png': the map needs the margins")
        ws.figure(args.png)
    if args.cloud:
        ws.point_cloud(args.cloud)
    print(json.dumps({"robot": args.robot, "kind": args.kind, "model": args.model,
                      "points": int(len(ws.points)), "inside": int(ws.inside.sum()),
                      "wall_s": ws.wall_s}, indent=2))
    return 0


def _params(args) -> int:
    import fnmatch

    from cdpr_env import _core

    if args.robot is not None:
        import cdpr_env
        from cdpr_env.robot import _spec

        d = cdpr_env.robot_description(args.robot)
        what = f"robot {d['name']} ({d['kind']}, {d['cables']} cables)"
        if d["planar_core"]:
            # The planar core runs it as paper mode, under paper mode's names.
            own = dict(_core.planar_settings(_spec(args.robot)))
            rows = [(n, own.get(n, v), *rest) for n, v, *rest in _core.parameter_table()]
            head = (f"{what}: the planar core runs it as paper mode, so `simulate --robot "
                    f"{args.robot} --set NAME=VALUE` takes paper mode's names; the file's values")
        else:
            rows = _core.robot_parameter_table(_spec(args.robot))
            head = (f"{what}: `simulate --robot {args.robot} --set NAME=VALUE`; the file's "
                    "values (the law's gains: its [gains] over the platform's defaults; - where "
                    "it has none)")
    else:
        rows = _core.parameter_table()
        head = ("paper mode's planar robot; `simulate --set NAME=VALUE` (a scalar broadcasts). "
                "Spatial robots and the other planar robot files: `cdpr-sim params --robot NAME|FILE`.")
    if args.pattern:
        pat = args.pattern.lower()
        rows = [r for r in rows if pat in r[0].lower() or fnmatch.fnmatch(r[0].lower(), pat)]
        if not rows:
            raise InvalidParameterError(f"invalid value for parameter 'pattern': no parameter matches {args.pattern!r}")

    def fmt(v: list[float]) -> str:
        if not v:
            return "-"
        if len(set(v)) == 1:
            return f"{v[0]:g}"
        return ",".join(f"{x:g}" for x in v)

    print(head)
    print(f"| name | {'value' if args.robot is not None else 'default'} | unit | range | meaning |")
    print("|---|---|---|---|---|")
    def cell(text: str) -> str:
        return text.replace("|", "\\|")   # a |v| in a meaning would split the row

    for name, default, unit, rng, meaning in rows:
        print(f"| {name} | {fmt(default)} | {cell(unit)} | {cell(rng)} | {cell(meaning)} |")
    return 0


def _check_out_folder(out: Path, name: str = "out") -> None:
    """Refuse ``out`` unless it is a folder, or could be made one, that this
    user can write in (``name``: the argument it came from); creates nothing."""
    import os

    p = os.path.realpath(out)
    # os.path.exists is False where a parent cannot be searched; the
    # access check below then names the folder that stops it.
    while not os.path.exists(p) and os.path.dirname(p) != p:
        p = os.path.dirname(p)
    if not os.path.isdir(p):
        raise InvalidParameterError(f"invalid value for parameter '{name}': '{p}' is not a folder")
    if not os.access(p, os.W_OK | os.X_OK):
        raise InvalidParameterError(f"invalid value for parameter '{name}': cannot write in '{p}'")


def _reproduce(args) -> int:
    from cdpr_env.reproduce import progress_bar, run_all, summary_markdown, write_outputs

    # Fail on an unusable output folder before minutes of simulation, not
    # after, and without creating it: a refused run leaves nothing behind.
    import os

    if os.path.lexists(args.out) and not os.path.isdir(args.out):
        raise InvalidParameterError(f"invalid value for parameter 'out': '{args.out}' is not a folder")
    _check_out_folder(args.out)
    # The outputs are staged beside the folder and moved in.
    _check_out_folder(Path(os.path.abspath(args.out)).parent)
    if args.robot is not None:
        import cdpr_env

        if cdpr_env.robot_description(args.robot)["kind"] == "spatial":
            from cdpr_env import reproduce_spatial

            if args.set or args.case != "all":
                raise InvalidParameterError(
                    "invalid value for parameter 'robot': a spatial reproduction takes no --set or --case")
            bar = progress_bar if sys.stderr.isatty() else None
            main_runs, sweep = reproduce_spatial.run_all(args.robot, progress=bar)
            reproduce_spatial.write_outputs(args.robot, main_runs, sweep, args.out)
            print(reproduce_spatial.summary_markdown(args.robot, main_runs, sweep))
            print(f"results written to {args.out}/")
            return 0
        if args.robot != "kntu_planar":
            raise InvalidParameterError(
                "invalid value for parameter 'robot': the paper reproduction runs the paper's robot; "
                "give a spatial robot or leave --robot out")
    cases = ("A", "B") if args.case == "all" else (args.case,)
    settings = _parse_set(args.set)
    # The settings checked by one control period before minutes of runs.
    from cdpr_env import simulate

    simulate(cases[0], duration=1e-3, settings=settings)
    results = run_all(cases, progress=progress_bar if sys.stderr.isatty() else None,
                      settings=settings)
    write_outputs(results, args.out)
    print(summary_markdown(results))
    print(f"results written to {args.out}/")
    return 0


if __name__ == "__main__":
    sys.exit(main())
