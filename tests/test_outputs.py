"""scopepilot.outputs: outputs are checked before the work, locked, written whole, never over an input."""

import os
import stat
from pathlib import Path

import pytest

from scopepilot.outputs import OutputError, OutputLock, atomic_path, atomic_write_text, check_output_dir, check_output_file


def test_an_output_folder_that_is_a_file_under_a_file_or_inside_the_input_is_refused(tmp_path):
    f = tmp_path / "file.txt"
    f.write_text("x")
    with pytest.raises(OutputError, match="--out: .* is a file, not a folder"):
        check_output_dir(f, "--out")
    with pytest.raises(OutputError, match="which is a file, not a folder"):
        check_output_dir(f / "sub", "--out")
    src = tmp_path / "videos"
    src.mkdir()
    with pytest.raises(OutputError, match="lies inside the input"):
        check_output_dir(src / "out", "--out", inputs=[src])
    with pytest.raises(OutputError, match="is the input"):
        check_output_dir(src, "--out", inputs=[src])
    assert check_output_dir(tmp_path / "new" / "deep", "--out", inputs=[src]) == tmp_path / "new" / "deep"


def test_an_output_file_that_is_its_input_is_refused(tmp_path):
    video = tmp_path / "v.mp4"
    video.write_bytes(b"data")
    with pytest.raises(OutputError, match="would destroy the input"):
        check_output_file(tmp_path / "." / "v.mp4", "--out", inputs=[video])
    assert video.read_bytes() == b"data"


def test_a_second_run_into_a_locked_folder_is_refused(tmp_path):
    with OutputLock(tmp_path / "run"):
        with pytest.raises(OutputError, match=f"in use by a running scopepilot \\(pid {os.getpid()}\\)"):
            OutputLock(tmp_path / "run").__enter__()
    with OutputLock(tmp_path / "run"):  # released: usable again
        pass
    assert not (tmp_path / "run" / OutputLock.NAME).exists()


def test_a_failed_write_leaves_the_old_file_and_no_part_file(tmp_path):
    path = tmp_path / "metrics.json"
    path.write_text("old")
    with pytest.raises(RuntimeError):
        with atomic_path(path) as tmp:
            tmp.write_text("half")
            raise RuntimeError("disk full")
    assert path.read_text() == "old" and sorted(p.name for p in tmp_path.iterdir()) == ["metrics.json"]


def test_a_finished_output_has_the_usual_mode(tmp_path):
    old = os.umask(0o022)
    try:
        atomic_write_text(tmp_path / "a.yaml", "x: 1\n")
    finally:
        os.umask(old)
    assert stat.S_IMODE((tmp_path / "a.yaml").stat().st_mode) == 0o644


def test_a_folder_no_file_can_be_created_in_is_refused_even_for_root():
    # /proc accepts no new file whatever the permission bits say (root passes os.access)
    with pytest.raises(OutputError, match="--out: cannot write into /proc"):
        check_output_file(Path("/proc/x.mp4"), "--out")
    with pytest.raises(OutputError, match="cannot write into /proc"):
        check_output_dir(Path("/proc/run"), "--out")
