"""The command line (`docs/cli.md`).

Exit status: 0 when the command did its job, 2 for invalid input (one message on stderr,
no traceback), 1 for an internal error.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import sys
from collections.abc import Sequence

from sandbox.errors import SandboxError
from sandbox.registry import METHODS

STUDIES = ("sim1", "sim2", "sim3", "exp1", "exp2")
FOXGLOVE_PORT = 8765  # `serve --foxglove` without a port (sandbox.ui.live's)


class _Parser(argparse.ArgumentParser):
    """argparse that reports usage errors as SandboxError (exit 2, one message)."""

    def error(self, message: str) -> None:  # type: ignore[override]
        raise SandboxError(f"{self.prog}: {message}")


def _tcp_port(text: str) -> int:
    """A TCP port number, 0 (any free one) to 65535."""
    try:
        port = int(text)
    except ValueError:
        port = -1
    if not 0 <= port <= 65535:
        raise argparse.ArgumentTypeError(f"a port is a number from 0 to 65535, got {text!r}")
    return port


def _measured_seconds(text: str) -> float:
    """How long `bench serve` measures [s]: more than its first second, which it leaves out
    (the page's first drags)."""
    try:
        seconds = float(text)
    except ValueError:
        seconds = math.nan
    if not seconds > 1.0 or not math.isfinite(seconds):
        raise argparse.ArgumentTypeError(f"more than 1 s (the first is left out), got {text!r}")
    return seconds


def _parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="sandbox", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)

    run = sub.add_parser("run", help="one headless run of a scene with its leader")
    run.add_argument("scene", help="scene file (YAML)")
    run.add_argument("--method", choices=METHODS.names())
    run.add_argument("--framework", choices=("proxy", "direct"))
    run.add_argument("--duration", type=float, help="simulated seconds (default: the scene's)")
    run.add_argument(
        "--set",
        dest="overrides",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="override a scene key by its dotted path",
    )
    run.add_argument(
        "--out",
        default=None,
        help="folder for metrics.json and trace.npz (default: out/<scene name>)",
    )
    run.add_argument(
        "--record",
        metavar="FILE",
        default=None,
        help="record every tick to FILE (MCAP; replay it with leader.kind: replay)",
    )

    reproduce = sub.add_parser("reproduce", help="run one of the paper's studies")
    reproduce.add_argument("study", choices=(*STUDIES, "all"))
    reproduce.add_argument("--out", default="results", help="folder for the results")

    serve = sub.add_parser("serve", help="the browser sandbox")
    serve.add_argument(
        "scene",
        nargs="?",
        default=None,
        help="scene file (default: scenes/ball_classification.yaml)",
    )
    serve.add_argument(
        "--host",
        default="127.0.0.1",
        help="interface to bind (default 127.0.0.1: this machine only)",
    )
    serve.add_argument("--port", type=int, default=8080)
    serve.add_argument(
        "--allow-remote-arm",
        action="store_true",
        help="serve a real arm (robot: franka) on a host other than loopback: "
        "anyone who opens the page can drive it",
    )
    serve.add_argument(
        "--record",
        metavar="FILE",
        default=None,
        help="record every tick to FILE (MCAP), from the start to Ctrl-C",
    )
    serve.add_argument(
        "--set",
        dest="overrides",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="override a key of the scene by its dotted path",
    )
    serve.add_argument(
        "--replay",
        metavar="FILE",
        default=None,
        help="play the recording FILE back with play/pause, speed and a timeline "
        "(drawn with SCENE, default: the scene it was recorded with)",
    )
    serve.add_argument(
        "--foxglove",
        metavar="PORT",
        type=_tcp_port,
        nargs="?",
        const=FOXGLOVE_PORT,
        default=None,
        help="also stream the recording's topics live on Foxglove's WebSocket protocol at "
        f"H:PORT (default {FOXGLOVE_PORT}; docs/foxglove.md)",
    )

    sweep = sub.add_parser("sweep", help="many runs of a scene over a grid and random draws")
    sweep.add_argument("spec", help="sweep spec file (YAML, docs/sweeps.md)")
    sweep.add_argument(
        "--backend",
        choices=("local", "ray"),
        default="local",
        help="local: a process pool on this machine; ray: Ray tasks",
    )
    sweep.add_argument(
        "--address",
        default=None,
        help="a running Ray cluster to join (default: a local Ray instance)",
    )
    sweep.add_argument(
        "--workers", type=int, default=None, help="local worker processes (default: one per core)"
    )
    sweep.add_argument(
        "--out",
        default="results/sweeps",
        help="folder for the sweep's folder (default results/sweeps)",
    )
    sweep.add_argument(
        "--resume",
        action="store_true",
        help="keep the rows of runs.csv and run only the missing ones",
    )

    bench = sub.add_parser("bench", help="performance benchmarks (median, p99)")
    bench.add_argument(
        "which", nargs="?", default="all", choices=("safety", "tick", "serve", "sweep", "all")
    )
    bench.add_argument("--json", action="store_true", help="print JSON instead of a table")
    bench.add_argument(
        "--browser",
        action="store_true",
        help="serve: a headless Chromium page attached too (Debian's chromium)",
    )
    bench.add_argument(
        "--no-pin",
        dest="pin",
        action="store_false",
        help="serve: no core kept for the loop (to compare)",
    )
    bench.add_argument(
        "--no-realtime",
        dest="realtime",
        action="store_false",
        help="serve: the loop without a real-time priority, as without root",
    )
    bench.add_argument(
        "--seconds",
        type=_measured_seconds,
        default=30.0,
        help="serve: how long to measure, more than 1 s (default 30 s)",
    )
    bench.add_argument(
        "--foxglove",
        action="store_true",
        help="serve: with --foxglove and a Foxglove client subscribed to every topic",
    )
    bench.add_argument(
        "--record", action="store_true", help="serve: with --record (to a temporary file)"
    )

    check = sub.add_parser("check", help="validate a scene file")
    check.add_argument("scene")
    check.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE")

    repair = sub.add_parser("repair", help="rewrite whole a recording that a crash cut short")
    repair.add_argument("file", help="the recording (MCAP)")
    repair.add_argument(
        "--out", default=None, help="write the whole recording here (default: in its place)"
    )

    sub.add_parser("schema", help="print the JSON Schema of scene files (for editors)")
    sub.add_parser("plugins", help="the installed plugins: leader kinds and safety methods")
    return parser


def _progress(done: int, total: int) -> None:
    if total < 2500 or (done % 250 and done != total):
        return
    width = 30
    filled = width * done // total
    sys.stderr.write(f"\r  [{'#' * filled}{'.' * (width - filled)}] {done}/{total} ticks")
    if done == total:
        sys.stderr.write("\n")
    sys.stderr.flush()


def _cmd_run(args: argparse.Namespace) -> int:
    from sandbox.run.runner import run_scene, summary
    from sandbox.scene import load_scene

    overrides = list(args.overrides)
    if args.method:
        overrides.append(f"safety.method={args.method}")
    if args.framework:
        overrides.append(f"safety.framework={args.framework}")
    if args.duration is not None:
        overrides.append(f"duration_s={args.duration}")
    scene = load_scene(args.scene, overrides)
    out = args.out if args.out is not None else f"out/{scene.name}"
    result = run_scene(
        scene, out_dir=out, progress=_progress if sys.stderr.isatty() else None, record=args.record
    )
    print(summary(result.metrics))
    print(
        f"  wrote {out}/metrics.json and {out}/trace.npz"
        + (f", recorded {args.record}" if args.record else "")
    )
    return 0


def _cmd_reproduce(args: argparse.Namespace) -> int:
    from sandbox.studies import run_study

    for study in STUDIES if args.study == "all" else (args.study,):
        run_study(study, args.out)
    return 0


def _cmd_sweep(args: argparse.Namespace) -> int:
    from sandbox.sweep import sweep

    result = sweep(
        args.spec,
        backend=args.backend,
        workers=args.workers,
        address=args.address,
        out_dir=args.out,
        resume=args.resume,
        progress=sys.stderr.isatty(),
        log=print,
    )
    return 130 if result.interrupted else 0


def _cmd_bench(args: argparse.Namespace) -> int:
    # with --json, stdout is the JSON alone: what the benchmarks' servers print (viser's
    # banner) goes to stderr
    with contextlib.redirect_stdout(sys.stderr) if args.json else contextlib.nullcontext():
        results = _bench_results(args)
    if args.json:
        print(json.dumps(results, indent=2))
    else:
        from sandbox import bench

        texts = [bench.format_safety(results["safety"])] if "safety" in results else []
        if "python_methods" in results:
            texts.append(bench.format_python_methods(results["python_methods"]))
        texts += [bench.format_tick(results["tick"])] if "tick" in results else []
        texts += [bench.format_serve(results["serve"])] if "serve" in results else []
        texts += [bench.format_sweep(results["sweep"])] if "sweep" in results else []
        print("\n\n".join(texts))
    return 0


def _bench_results(args: argparse.Namespace) -> dict:
    from sandbox import bench

    results: dict = {}
    if args.which in ("safety", "all"):
        results["safety"] = bench.run_safety_benchmarks()
        results["python_methods"] = bench.bench_python_method()
    if args.which in ("tick", "all"):
        results["tick"] = bench.bench_tick()
    if args.which in ("serve", "all"):
        results["serve"] = bench.bench_serve(
            seconds=args.seconds,
            browser=args.browser,
            pin=args.pin,
            realtime=args.realtime,
            foxglove=args.foxglove,
            record=args.record,
        )
    if args.which in ("sweep", "all"):
        results["sweep"] = bench.bench_sweep()
    return results


def _cmd_check(args: argparse.Namespace) -> int:
    from sandbox.run.session import check_scene
    from sandbox.scene import load_scene

    scene = load_scene(args.scene, args.overrides)
    check_scene(scene)
    n = len(scene.objects)
    print(
        f"{args.scene}: ok ({scene.name}: robot {scene.robot}, {n} object{'' if n == 1 else 's'}, "
        f"leader {scene.leader.kind})"
    )
    return 0


def _cmd_repair(args: argparse.Namespace) -> int:
    from sandbox.run.recording.recorder import repair

    cut, seconds = repair(args.file, args.out)
    where = f" into {args.out}" if args.out else ""
    if cut:
        print(f"{args.file}: cut short; rewrote its {seconds:.2f} s whole{where}")
    elif args.out:
        print(f"{args.file}: whole already; copied its {seconds:.2f} s{where}")
    else:
        print(f"{args.file}: whole already ({seconds:.2f} s), left as it is")
    return 0


def _cmd_schema(args: argparse.Namespace) -> int:
    from sandbox.scene.schema import schema_text

    sys.stdout.write(schema_text())
    return 0


def _cmd_plugins(args: argparse.Namespace) -> int:
    from sandbox.registry import LEADERS

    found = [info for registry in (LEADERS, METHODS) for info in registry.plugins]
    if not found:
        print("no plugins installed (entry-point groups sandbox.leaders, sandbox.methods)")
        return 0
    rows = [("group", "name", "package", "version", "status")]
    rows += [(p.group, p.name, p.package, p.version, p.error if p.error else "ok") for p in found]
    widths = [max(len(row[i]) for row in rows) for i in range(4)]
    for row in rows:
        print(
            "  ".join(cell.ljust(w) for cell, w in zip(row, widths, strict=False)) + "  " + row[4]
        )
    return 0


def _cmd_serve(args: argparse.Namespace) -> int:
    from sandbox.paths import SCENES_DIR
    from sandbox.ui.app import serve

    serve(
        args.scene,
        scenes_dir=SCENES_DIR,
        host=args.host,
        port=args.port,
        record=args.record,
        overrides=args.overrides,
        replay=args.replay,
        remote_arm=args.allow_remote_arm,
        foxglove=args.foxglove,
    )
    return 0


COMMANDS = {
    "serve": _cmd_serve,
    "run": _cmd_run,
    "reproduce": _cmd_reproduce,
    "sweep": _cmd_sweep,
    "bench": _cmd_bench,
    "check": _cmd_check,
    "repair": _cmd_repair,
    "schema": _cmd_schema,
    "plugins": _cmd_plugins,
}


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of `python -m sandbox`; returns the exit status."""
    try:
        args = _parser().parse_args(argv)
        return COMMANDS[args.command](args)
    except SandboxError as e:
        print(f"error: {e}", file=sys.stderr)
        return e.exit_status
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130
