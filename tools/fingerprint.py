"""What the sandbox computes, as one JSON file, to prove a change leaves it unchanged.

    python tools/fingerprint.py write OUT.json      # every shipped scene, study and replay
    python tools/fingerprint.py compare A.json B.json

For every shipped scene with a scripted leader: its `metrics.json` and a SHA-256 of every
per-tick array of its trace; for every study: its `results.json`; for one recorded run: the
recorded messages and the replay's metrics and trace. Wall-clock quantities (timings, wall
time, log times) are left out: everything else must be equal to the bit. Run it from a
checkout; it imports the `sandbox` beside this folder, not an installed one.
"""

from __future__ import annotations

import argparse
import contextlib
import hashlib
import io
import json
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

WALL_CLOCK = {"timing", "wall_time_s", "tick_us", "safety_us", "late_ticks", "timestamp"}


def _strip(value):
    """`value` without its wall-clock keys (at any depth)."""
    if isinstance(value, dict):
        return {k: _strip(v) for k, v in value.items() if k not in WALL_CLOCK}
    if isinstance(value, list):
        return [_strip(v) for v in value]
    return value


def _trace_hashes(trace) -> dict[str, str]:
    import numpy as np

    arrays = trace.arrays() if hasattr(trace, "arrays") else trace
    return {
        name: hashlib.sha256(np.ascontiguousarray(values).tobytes()).hexdigest()
        for name, values in sorted(arrays.items())
        if name not in WALL_CLOCK
    }


def _run(scene) -> dict:
    from sandbox.run.runner import run_scene

    result = run_scene(scene)
    return {"metrics": _strip(result.metrics), "trace": _trace_hashes(result.trace)}


def scenes() -> dict:
    from sandbox.paths import SCENES_DIR
    from sandbox.scene import load_scene

    out = {}
    for path in sorted(SCENES_DIR.glob("*.yaml")):
        scene = load_scene(path)
        if scene.leader.kind in ("scripted", "pick_and_place"):
            print(f"scene {path.name}", file=sys.stderr, flush=True)
            out[path.name] = _run(scene)
    return out


def studies(folder: Path) -> dict:
    from sandbox.cli import STUDIES
    from sandbox.studies import run_study

    out = {}
    for study in STUDIES:
        print(f"study {study}", file=sys.stderr, flush=True)
        with contextlib.redirect_stdout(io.StringIO()):
            run_study(study, folder)
        out[study] = _strip(json.loads((folder / study / "results.json").read_text()))
    return out


def replay(folder: Path) -> dict:
    """Record Simulation 3's scene, read the recording back, replay it through the loop."""
    import json as _json

    from mcap.reader import make_reader

    from sandbox.paths import SCENES_DIR
    from sandbox.run.runner import run_scene
    from sandbox.scene import load_scene

    print("replay", file=sys.stderr, flush=True)
    recording = folder / "sim3.mcap"
    run_scene(load_scene(SCENES_DIR / "sim3_separated.yaml"), record=recording)
    messages = []
    with open(recording, "rb") as f:
        for _, channel, message in make_reader(f).iter_messages(log_time_order=False):
            messages.append([channel.topic, _strip(_json.loads(message.data))])
    digest = hashlib.sha256(_json.dumps(messages, sort_keys=True).encode()).hexdigest()
    import yaml

    data = yaml.safe_load((SCENES_DIR / "sim3_separated.yaml").read_text())
    data["leader"] = {"kind": "replay", "file": str(recording)}
    replay_scene = folder / "sim3_replay.yaml"
    replay_scene.write_text(yaml.safe_dump(data))
    scene = load_scene(replay_scene)
    return {"recorded_messages": len(messages), "recorded_sha256": digest, **_run(scene)}


def write(path: Path) -> None:
    with tempfile.TemporaryDirectory() as tmp:
        data = {"scenes": scenes(), "replay": replay(Path(tmp)), "studies": studies(Path(tmp))}
    path.write_text(json.dumps(data, indent=1, sort_keys=True) + "\n")
    print(f"wrote {path}", file=sys.stderr)


def _differences(a, b, at: str = "") -> list[str]:
    if isinstance(a, dict) and isinstance(b, dict):
        out = []
        for key in sorted(set(a) | set(b)):
            if key not in a or key not in b:
                out.append(f"{at}.{key}: only in {'B' if key not in a else 'A'}")
            else:
                out += _differences(a[key], b[key], f"{at}.{key}")
        return out
    if isinstance(a, list) and isinstance(b, list) and len(a) == len(b):
        return [
            d
            for i, (x, y) in enumerate(zip(a, b, strict=True))
            for d in _differences(x, y, f"{at}[{i}]")
        ]
    return [] if a == b else [f"{at}: {a!r} != {b!r}"]


def compare(a: Path, b: Path) -> int:
    found = _differences(json.loads(a.read_text()), json.loads(b.read_text()))
    for line in found[:50]:
        print(line)
    print(f"{len(found)} differences" if found else "identical")
    return 1 if found else 0


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)
    sub.add_parser("write").add_argument("out", type=Path)
    cmp = sub.add_parser("compare")
    cmp.add_argument("a", type=Path)
    cmp.add_argument("b", type=Path)
    args = parser.parse_args()
    if args.command == "write":
        write(args.out)
        return 0
    return compare(args.a, args.b)


if __name__ == "__main__":
    sys.exit(main())
