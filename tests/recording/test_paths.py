"""A run's output names claimed atomically, recordings written under a temporary name
(posforce.recording.paths, the Recorder's ``partial``), and a recording that cannot be
written (a full disk) leaves nothing (issue 21)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import threading

import pytest

from posforce.errors import RecordingError, UsageError
from posforce.recording.paths import (
    claim_outputs,
    claim_owners,
    claim_path,
    partial_path,
    remove_if_empty,
)
from posforce.recording.reader import read_recording
from posforce.recording.writer import open_recording
from tests.doubles import synthetic_run


def _dead_pid() -> int:
    proc = subprocess.Popen([sys.executable, "-c", "pass"])
    proc.wait()
    return proc.pid


def test_a_name_claimed_by_a_live_run_is_not_shared(tmp_path):
    names = [tmp_path / "nonadaptive.rrd", tmp_path / "fig2_platform_path.png"]
    first = claim_outputs(names, pids=[os.getpid()])
    assert first.tag == "" and claim_owners(names[0]) == [os.getpid()]
    # nothing exists yet: only the claim tells a second run the names are taken
    assert not any(p.exists() for p in names)
    second = claim_outputs(names, pids=[os.getpid()])
    assert second.tag == "-1"
    assert [p.name for p in second.paths] == ["nonadaptive-1.rrd", "fig2_platform_path-1.png"]
    with pytest.raises(UsageError, match=r"--force: .*nonadaptive.rrd is being written by "
                                         r"another posforce run"):
        claim_outputs(names, force=True)
    first.release()
    assert not claim_path(names[0]).exists()
    assert claim_outputs(names, force=True).tag == ""


def test_a_stale_claim_is_taken_over(tmp_path):
    path = tmp_path / "adaptive.rrd"
    claim_path(path).write_text(json.dumps([_dead_pid()]))  # a run killed outright
    assert claim_owners(path) == []
    assert claim_outputs([path]).tag == ""
    assert claim_owners(path) == [os.getpid()]


def test_runs_claiming_at_once_each_get_their_own_names(tmp_path):
    names = [tmp_path / "nonadaptive.rrd", tmp_path / "fig3_platform_errors.png"]
    tags: list[str] = []
    barrier = threading.Barrier(8)

    def claim() -> None:
        barrier.wait()
        tags.append(claim_outputs(names, pids=[os.getpid()]).tag)

    threads = [threading.Thread(target=claim) for _ in range(8)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert sorted(tags) == sorted(["", "-1", "-2", "-3", "-4", "-5", "-6", "-7"])


def test_a_directory_that_cannot_be_written_is_refused_by_the_claim(tmp_path):
    target = tmp_path / "not-a-dir"
    target.write_text("")
    with pytest.raises(UsageError, match=r"--out .*not-a-dir: cannot write there"):
        claim_outputs([target / "nonadaptive.rrd"])


def test_remove_if_empty_keeps_a_directory_with_anything_but_our_claims(tmp_path):
    out = tmp_path / "out"
    out.mkdir()
    claim = claim_outputs([out / "nonadaptive.rrd"])
    assert remove_if_empty(out) and not out.exists()
    out.mkdir()
    claim = claim_outputs([out / "nonadaptive.rrd"], pids=[_dead_pid()])
    assert not remove_if_empty(out) and out.exists()  # someone else's claim
    claim.release()


def test_a_partial_recording_is_renamed_when_closed_and_its_claim_dropped(tmp_path):
    segs, static = synthetic_run(100, 2, t_end=1.0)
    path = tmp_path / "nonadaptive.rrd"
    claim_outputs([path])
    rec = open_recording(path, "nonadaptive", static, notify=lambda m: None, partial=True,
                         send_every=0.0)
    rec.log_segment(*segs[0])
    assert partial_path(path).exists() and not path.exists()  # written under its temp name
    assert rec.kept
    rec.log_segment(*segs[1])
    rec.finish({"status": "completed"})
    assert path.exists() and not partial_path(path).exists() and not claim_path(path).exists()
    t, _, meta = read_recording(path)
    assert t.size == 100 and meta["extra"]["status"] == "completed"


@pytest.mark.skipif(not os.path.exists("/dev/full"), reason="no /dev/full")
def test_a_recording_on_a_full_disk_fails_in_one_line_and_leaves_nothing(tmp_path):
    segs, static = synthetic_run(2000, 2, t_end=1.0)
    path = tmp_path / "nonadaptive.rrd"
    partial_path(path).symlink_to("/dev/full")  # every write: ENOSPC
    rec = open_recording(path, "nonadaptive", static, notify=lambda m: None, partial=True,
                         send_every=0.0)
    with pytest.raises(RecordingError, match=r"^cannot write .*nonadaptive.rrd \(") as info:
        for t, sig in segs:
            rec.log_segment(t, sig)
        rec.finish({})
    assert "\n" not in str(info.value)
    rec.discard()
    assert not path.exists() and not os.path.lexists(partial_path(path))
