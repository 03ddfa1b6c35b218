"""Atomic writes: nothing half-written, existing files untouched on failure, normal permissions."""

import os
import stat

import pytest

from fitkit._atomic import OutputError, atomic_path, write_text


def test_write_and_mode(tmp_path):
    target = write_text(tmp_path / "a.txt", "hello")
    assert target.read_text() == "hello"
    mask = os.umask(0)
    os.umask(mask)
    assert stat.S_IMODE(target.stat().st_mode) == 0o666 & ~mask


def test_failure_leaves_existing_file_and_no_temp(tmp_path):
    target = tmp_path / "a.txt"
    target.write_text("old")
    with pytest.raises(RuntimeError):
        with atomic_path(target) as tmp:
            tmp.write_text("partial")
            raise RuntimeError("boom")
    assert target.read_text() == "old"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.txt"]


def test_interrupt_leaves_nothing(tmp_path):
    target = tmp_path / "b.txt"
    with pytest.raises(KeyboardInterrupt):
        with atomic_path(target) as tmp:
            tmp.write_text("partial")
            raise KeyboardInterrupt
    assert list(tmp_path.iterdir()) == []


def test_missing_folder_named(tmp_path):
    with pytest.raises(FileNotFoundError, match="does not exist"):
        write_text(tmp_path / "nope" / "c.txt", "x")


def _kinds(tmp_path):
    """(name, path) of every non-regular target this test can make here."""
    fifo = tmp_path / "fifo.h"
    os.mkfifo(fifo)
    folder = tmp_path / "folder.h"
    folder.mkdir()
    real = tmp_path / "real.h"
    real.write_text("old")
    link = tmp_path / "link.h"
    link.symlink_to(real)
    out = [("FIFO", fifo), ("directory", folder), ("symbolic link", link)]
    try:
        dev = tmp_path / "null.h"
        os.mknod(dev, stat.S_IFCHR | 0o666, os.makedev(1, 3))  # /dev/null's numbers, in the test's folder
        out.append(("character device", dev))
    except PermissionError:  # not root: devices cannot be made here
        pass
    return out


def test_non_regular_targets_are_refused_and_left_alone(tmp_path):
    for kind, target in _kinds(tmp_path):
        before = os.lstat(target)
        with pytest.raises(OutputError, match=str(target.name)):
            write_text(target, "new")
        after = os.lstat(target)
        assert stat.S_IFMT(after.st_mode) == stat.S_IFMT(before.st_mode), kind
        assert after.st_ino == before.st_ino, kind
    assert (tmp_path / "real.h").read_text() == "old"  # the link's target is untouched
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]  # no temporary left


FORMATS = (".h", ".glsl", ".hlsl", ".json", ".exr")


@pytest.mark.parametrize("limit", [64, 300])  # bytes: below every file written (the JSON is ≈ 330)
def test_full_disk_keeps_the_previous_file(tmp_path, limit):
    """Every export format written under a file-size limit (RLIMIT_FSIZE: the kernel fails the writes as a full
    disk would, whatever writes them — OpenEXR's C library included): exit 1, one line on stderr naming the
    file, the previous file byte for byte, no temporary left."""
    import subprocess
    import sys

    # the limit is set by the child itself (no preexec_fn: forking a process that runs JAX's threads can deadlock)
    script = ("import resource, signal, sys\n"
              "limit = int(sys.argv[1])\n"
              "if limit: signal.signal(signal.SIGXFSZ, signal.SIG_IGN); "
              "resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))\n"
              "from fitkit_cli.main import main\n"
              "for path in sys.argv[3:]: print(main(['export', sys.argv[2], '-q', '-o', path]), flush=True)\n")
    paths = [tmp_path / f"model{ext}" for ext in FORMATS]
    subprocess.run([sys.executable, "-c", script, "0", "blinn(100)", *map(str, paths)], check=True, cwd=tmp_path,
                   capture_output=True, timeout=120)
    old = {path: path.read_bytes() for path in paths}
    proc = subprocess.run([sys.executable, "-c", script, str(limit), "blinn(200)", *map(str, paths)],
                          capture_output=True, text=True, cwd=tmp_path, timeout=120)
    assert proc.stdout.split() == ["1"] * len(FORMATS), (proc.stdout, proc.stderr)
    errors = proc.stderr.strip().splitlines()
    assert len(errors) == len(FORMATS), proc.stderr
    for path, line in zip(old, errors):
        assert line.startswith(f"fitkit export: error: {path}: ") and "previous file is unchanged" in line, line
        assert path.read_bytes() == old[path], path
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(p.name for p in old)
