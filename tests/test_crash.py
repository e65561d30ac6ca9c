"""A crash loses at most half a second of a recording: the writer completes a chunk every
`CHUNK_S` of recorded time, the readers read a file cut short up to its last complete chunk
(and say so once), and `repair` rewrites it whole. The processes are killed with SIGKILL, as
a crash or the OOM killer would."""

from __future__ import annotations

import os
import pty
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from mcap.reader import make_reader
from mcap.stream_reader import StreamReader
from test_recording import PANDA
from test_serve import free_port, served_tool

from sandbox.errors import SandboxError
from sandbox.run.recording.recorder import CHUNK_S, read_mcap, read_recording
from sandbox.run.runner import run_scene
from sandbox.scene import scene_from_dict

ROOT = Path(__file__).resolve().parents[1]
LOSS_S = 0.75  # what a crash may lose at most, with margin for the tick in flight [s]


@pytest.fixture(scope="module")
def whole(tmp_path_factory) -> Path:
    """A whole 3-s recording of the Panda scene."""
    path = tmp_path_factory.mktemp("crash") / "whole.mcap"
    run_scene(scene_from_dict(PANDA, "inline"), record=path)
    return path


def chunk_spans(path: Path) -> list[float]:
    """The recorded time each complete chunk of a file spans [s]."""
    with open(path, "rb") as f:
        spans = []
        try:
            for record in StreamReader(f, emit_chunks=True).records:
                if type(record).__name__ == "Chunk":
                    spans.append((record.message_end_time - record.message_start_time) * 1e-9)
        except Exception:  # the cut
            pass
    return spans


def test_a_chunk_is_completed_every_half_second(whole):
    spans = chunk_spans(whole)
    assert len(spans) >= 3 / CHUNK_S - 1
    assert max(spans) <= CHUNK_S + 0.002 + 1e-9  # a chunk ends on the tick past CHUNK_S


@settings(max_examples=25, deadline=None)
@given(fraction=st.floats(0.0, 1.0))
def test_a_file_cut_anywhere_reads_as_a_prefix_of_the_recording(whole, tmp_path_factory, fraction):
    """Cut at any byte: the reader gives the ticks of the complete chunks before the cut,
    the recording's own first ticks, or, cut before the first chunk, an error naming the
    file."""
    data = whole.read_bytes()
    full = read_recording(whole)
    cut = tmp_path_factory.mktemp("cut") / "cut.mcap"
    kept = int(len(data) * fraction)
    cut.write_bytes(data[:kept])
    try:
        rec = read_recording(cut)
    except SandboxError as e:
        assert str(cut) in str(e)
        assert fraction < 0.3  # only a cut before the first chunk's end
        return
    k = len(rec.t)
    np.testing.assert_array_equal(rec.t, full.t[:k])
    np.testing.assert_array_equal(rec.p_proxy, full.p_proxy[:k])
    assert read_mcap(cut).cut == (kept < len(data) - 8)  # the footer whole, then the magic


def test_a_cut_file_is_said_once_and_repair_rewrites_it_whole(whole, tmp_path, capsys):
    data = whole.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: len(data) * 2 // 3])
    first = read_recording(cut)
    read_recording(cut)  # the second read says nothing
    said = capsys.readouterr().err
    assert said.count("ended early") == 1
    end = float(re.search(r"at t = ([\d.]+) s", said).group(1))
    assert end == pytest.approx(first.t[-1], abs=0.005)
    assert "python -m sandbox repair" in said
    done = subprocess.run(
        [sys.executable, "-m", "sandbox", "repair", str(cut)],
        cwd=ROOT,
        capture_output=True,
        text=True,
    )
    assert done.returncode == 0, done.stderr
    assert "cut short; rewrote its" in done.stdout
    with open(cut, "rb") as f:  # whole: the seeking reader and its summary work
        summary = make_reader(f).get_summary()
    assert summary.statistics.channel_message_counts
    again = read_recording(cut)
    np.testing.assert_array_equal(again.p_follower, first.p_follower)
    assert not read_mcap(cut).cut
    assert capsys.readouterr().err == ""
    done = subprocess.run(
        [sys.executable, "-m", "sandbox", "repair", str(cut)],
        cwd=ROOT,
        capture_output=True,
        text=True,
    )
    assert done.returncode == 0 and "whole already" in done.stdout


def test_repair_of_a_file_that_is_no_recording_is_a_user_error(tmp_path):
    junk = tmp_path / "junk.mcap"
    junk.write_bytes(b"not an mcap file at all")
    done = subprocess.run(
        [sys.executable, "-m", "sandbox", "repair", str(junk)],
        cwd=ROOT,
        capture_output=True,
        text=True,
    )
    assert done.returncode == 2
    assert str(junk) in done.stderr and "not a readable MCAP recording" in done.stderr
    assert junk.read_bytes() == b"not an mcap file at all"  # nothing lost


def kill_group(process: subprocess.Popen) -> None:
    os.killpg(process.pid, signal.SIGKILL)
    process.wait(timeout=30)


def test_a_sigkill_of_serve_record_keeps_all_but_the_last_half_second(tmp_path):
    """`serve --record` killed 9 s after the page is up: the recording keeps at least 8.25 s,
    and `serve --replay` shows it in the page."""
    recording = tmp_path / "served.mcap"
    port = free_port()
    process = subprocess.Popen(
        [sys.executable, "-m", "sandbox", "serve", "--port", str(port), "--record", str(recording)],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        start_new_session=True,
    )
    try:
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline:
            line = process.stdout.readline()
            if line.startswith("sandbox:") or process.poll() is not None:
                break
        assert process.poll() is None
        time.sleep(9.0)
    finally:
        kill_group(process)
    assert read_mcap(recording).cut  # killed: no summary
    rec = read_recording(recording)
    assert rec.t[-1] >= 9.0 - LOSS_S
    tool = served_tool("--replay", str(recording))
    assert np.isfinite(tool).all()
    assert np.min(np.linalg.norm(rec.p_follower - tool, axis=1)) < 1e-6  # a recorded tick


def test_a_sigkill_during_run_record_keeps_all_but_the_last_half_second(tmp_path):
    """`run --record` of a long scene killed while it runs (faster than real time): the
    recording holds every tick its progress line (on a terminal: a pseudo-terminal here)
    had counted, but the last CHUNK_S."""
    recording = tmp_path / "run.mcap"
    terminal, stderr = pty.openpty()
    process = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "sandbox",
            "run",
            "scenes/ball_classification.yaml",
            "--duration",
            "120",
            "--record",
            str(recording),
            "--out",
            str(tmp_path / "out"),
        ],
        cwd=ROOT,
        stdout=subprocess.DEVNULL,
        stderr=stderr,
        start_new_session=True,
    )
    os.close(stderr)
    counted, progress = 0, b""
    try:
        deadline = time.monotonic() + 120
        while counted < 6000 and time.monotonic() < deadline:  # 12 s of recorded time
            progress += os.read(terminal, 4096)
            found = re.findall(rb"(\d+)/60000 ticks", progress)
            counted = int(found[-1]) if found else 0
        assert process.poll() is None, progress.decode(errors="replace")
    finally:
        kill_group(process)
        os.close(terminal)
    rec = read_recording(recording)
    assert rec.t[-1] >= counted * 0.002 - LOSS_S
    assert max(chunk_spans(recording)) <= CHUNK_S + 0.002 + 1e-9
