"""The `sojo` command line: run, plan, study, validate, cases, bench.

Every command takes a scene file or the name of a bundled scene. A malformed scene prints
the checker's message (key, value, what is allowed) and exits with status 2, never a
traceback; a run that goes unstable prints its diagnosis and exits with status 3.
"""
from __future__ import annotations

import argparse
import pathlib
import sys

from .validation import SceneError


def _scene(arg: str, sets=()):
    """The scene file or bundled scene `arg`, with `--set KEY=VALUE` overrides (rechecked)."""
    from .bundled import resolve
    from .scene import load_scene
    scene = load_scene(resolve(arg))
    if sets:
        values = {}
        for item in sets:
            if "=" not in item:
                raise SceneError(f"--set {item!r}: write KEY=VALUE, e.g. nearshore.spacing=0.3")
            key, value = item.split("=", 1)
            values[key] = _number(value)
        scene = scene.with_values(**values)
    return scene


def cmd_cases(args) -> int:
    from .bundled import bundled_scenes
    from .scene import load_scene
    print(f"{'name':18s} {'stages':28s} description")
    for name, path in bundled_scenes().items():
        s = load_scene(path)
        stages = "+".join(k for k in ("offshore", "coupling", "nearshore", "loads") if getattr(s, k))
        print(f"{name:18s} {stages:28s} {s.description}")
    return 0


def cmd_plan(args) -> int:
    from .planner import make_plan
    scene = _scene(args.scene, args.set)
    plan = make_plan(scene, from_boundary=bool(getattr(args, "from_boundary", None)))
    if args.from_boundary and plan.runs("nearshore"):
        from .pipeline import check_boundary_file
        check_boundary_file(scene, args.from_boundary)
    print(f"scene {scene.name}: {scene.description}")
    print(f"duration {scene.duration:g} s; outputs: {', '.join(scene.outputs)}")
    for line in plan.lines():
        print(line)
    from .plan_time import time_estimate
    t = time_estimate(scene, plan)
    kern = (f"compiling {len(t['cold_kernels'])} of {t['kernels']} numba kernels (cold cache, "
            f"once) {t['compile_s']:.3g} s" + (f" + loading the rest {t['load_s']:.3g} s"
                                               if t["load_s"] else "")
            if t["cold"] else f"loading {t['kernels']} cached numba kernels {t['load_s']:.3g} s")
    print(f"estimated wall time: {t['total_s']:.3g} s on an idle machine = start-up "
          f"{t['startup_s']:.3g} s + {kern} + stages {t['stages_s']:.3g} s"
          + (f" + converged start {t['converged_start_s']:.3g} s (a linear solve of "
             f"{t['converged_start_unknowns']} unknowns)" if t["converged_start_unknowns"] else "")
          + (f" + figures {t['figures_s']:.3g} s" if t["figures_s"] else "")
          + " (cases/costs.py: measured throughput and start-up)")
    from .planner import disk_room, output_bytes
    files = output_bytes(scene, plan)
    need = sum(files.values())
    out = pathlib.Path(args.out or f"out_{scene.name}")
    free, warn = disk_room(out, need)
    print(f"outputs: about {need / 1e6:.3g} MB in {out}/ ("
          + ", ".join(f"{k} {v / 1e6:.2g} MB" for k, v in files.items()) + f"); "
          f"{free / 1e9:.3g} GB free there")
    if warn:
        print(f"warning: {warn}")
    if args.ranks:
        from .scaling import predict_ranks
        for line in predict_ranks(scene, args.ranks):
            print(line)
    return 0


def cmd_run(args) -> int:
    from .pipeline import run_scene
    scene = _scene(args.scene, args.set)
    out = pathlib.Path(args.out or f"out_{scene.name}")
    # under mpiexec -n N every rank runs this (run_scene takes the world communicator);
    # rank 0 alone prints
    summary = run_scene(scene, out, force=args.force, progress=not args.quiet,
                        from_boundary=args.from_boundary, restart=args.restart)
    if _rank() != 0:
        return 0
    print(f"wrote {out}/ ; summary:")
    for name, st in summary["stages"].items():
        if st["ran"]:
            print(f"  {name:10s} ran in {st['wall_s']:.3g} s, {st['steps']} steps")
        else:
            print(f"  {name:10s} skipped: {st['reason']}")
    for name, chk in summary.get("checks", {}).items():
        print(f"  check {name}: error {chk['error']:.4g} (tolerance {chk['tolerance']:.3g}) "
              f"{'PASS' if chk['passed'] else 'FAIL'}")
    return 0


def cmd_study(args) -> int:
    from .study import run_study
    if args.scene == "fem":
        from .study import run_fem_study
        rows = run_fem_study(args.vary, pathlib.Path(args.out or "study_fem"), force=args.force)
        return 0 if rows else 1
    scene = _scene(args.scene, args.set)
    varies = []
    for v in args.vary:
        if "=" not in v:
            raise SceneError(f"--vary {v!r}: write KEY=V1,V2,... e.g. offshore.grid.dx=0.5,0.25")
        key, values = v.split("=", 1)
        varies.append((key, [_number(x) for x in values.split(",") if x]))
    rows = run_study(scene, varies, pathlib.Path(args.out or f"study_{scene.name}"),
                     force=args.force)
    return 0 if rows else 1


def _number(text: str):
    """A --set value as TOML reads it (0.3, 2, true, [1, 2], "a b"); a bare word that is not
    TOML (nonlinear, following) stays a string."""
    import tomllib
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        return text


def cmd_validate(args) -> int:
    from .validate import list_checks, run_validate
    if args.list:
        print(list_checks())
        return 0
    ok = run_validate(args.names)
    return 0 if ok else 1


def cmd_bench(args) -> int:
    import runpy
    root = pathlib.Path(__file__).resolve().parent.parent / "benchmarks"
    for name in args.which:
        path = root / f"bench_{name}.py"
        if not path.exists():
            raise SceneError(f"no benchmark {name!r}; have: "
                             + ", ".join(p.stem[6:] for p in sorted(root.glob("bench_*.py"))))
        runpy.run_path(str(path), run_name="__main__")
    return 0


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="sojo", description="Coupled multiscale tsunami toolkit.")
    sub = p.add_subparsers(dest="command", required=True)
    r = sub.add_parser("run", help="run the stages a scene needs")
    r.add_argument("scene", help="scene file or bundled scene name (see `sojo cases`)")
    r.add_argument("--out", help="output folder (default out_<scene>)")
    r.add_argument("--force", action="store_true", help="write into a non-empty output folder")
    r.add_argument("--quiet", action="store_true", help="no progress bars")
    r.add_argument("--restart", action="store_true",
                   help="continue the run in --out from its last checkpoint "
                        "(nearshore.checkpoint_every), on the rank count that wrote it; an "
                        "offshore stage is not run again (its outputs in --out are reused)")
    r.add_argument("--from", dest="from_boundary", help="feed the nearshore stage from a saved "
                   "boundary.nc instead of running the offshore stage")
    r.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="override a scene key, e.g. --set nearshore.spacing=0.3")
    r.set_defaults(func=cmd_run)
    pl = sub.add_parser("plan", help="what would run, why, and what it costs")
    pl.add_argument("scene")
    pl.add_argument("--ranks", type=int, default=0, help="predict the slice-grid balance on N ranks")
    pl.add_argument("--from", dest="from_boundary")
    pl.add_argument("--out", help="the output folder the run would write (default out_<scene>): "
                    "its disk is checked for room")
    pl.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                    help="override a scene key, e.g. --set nearshore.spacing=0.3")
    pl.set_defaults(func=cmd_plan)
    st = sub.add_parser("study", help="accuracy against cost over a resolution knob")
    st.add_argument("scene", help="scene file or bundled name; 'fem' studies the structural "
                    "model (cantilever strip vs beam theory) over order=... and size=...")
    st.add_argument("--vary", action="append", required=True, help="KEY=V1,V2,...")
    st.add_argument("--out")
    st.add_argument("--force", action="store_true")
    st.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                    help="override a scene key in every run of the study")
    st.set_defaults(func=cmd_study)
    v = sub.add_parser("validate", help="the bundled analytic and experimental checks")
    v.add_argument("names", nargs="*", help="the checks to run (default: all of them, which "
                   "takes a while); `sojo validate --list` names them")
    v.add_argument("--list", action="store_true",
                   help="name every check and what its error is measured against; run none")
    v.set_defaults(func=cmd_validate)
    c = sub.add_parser("cases", help="list bundled scenes")
    c.set_defaults(func=cmd_cases)
    b = sub.add_parser("bench", help="throughput benchmarks")
    b.add_argument("which", nargs="*", default=["offshore", "nearshore"],
                   help="benchmarks/bench_WHICH.py to run (default: offshore nearshore)")
    b.set_defaults(func=cmd_bench)
    return p


def _rank() -> int:
    """This process's MPI rank: 0 without mpiexec. Read from the launcher's environment when
    MPI was not initialised yet (a scene refused before the run started)."""
    mod = sys.modules.get("nearshore.mpi")
    if mod is not None:
        return int(mod.comm().rank)
    import os
    for key in ("PMI_RANK", "OMPI_COMM_WORLD_RANK", "PMIX_RANK"):
        if os.environ.get(key, "").isdigit():
            return int(os.environ[key])
    return 0


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    try:
        rc = args.func(args)
        sys.stdout.flush()          # a closed pipe raises here, inside the handlers below
        return rc
    except (SceneError, FileExistsError) as err:
        if _rank() == 0:        # under mpiexec every rank refuses alike: say it once
            print(f"sojo: error: {err}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("sojo: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:
        # the reader left (`sojo cases | head`): as a shell tool does, stop quietly; stdout
        # goes to devnull so that the interpreter's own flush at exit does not raise again
        import os
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 141
    except Exception as err:
        # the solvers' and the hand-over's own errors, known by name: importing their modules
        # here would load every solver to run one command
        name = type(err).__name__
        if name == "InstabilityError":
            if _rank() == 0:
                print(f"sojo: the run went unstable: {err}", file=sys.stderr)
            return 3
        if name == "HandoverError":
            if _rank() == 0:
                print(f"sojo: error: {err}", file=sys.stderr)
            return 2
        raise


if __name__ == "__main__":
    sys.exit(main())
