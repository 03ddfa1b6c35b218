"""Write files atomically: to a temporary file beside the target, then rename.

One write path for every output fitkit writes (model files, headers, EXR tables, reports, caches):

- the target is checked first: anything that is not a regular file (a device node, a FIFO, a
  socket, a directory) or is a symbolic link is refused, so ``-o /dev/null`` never replaces a
  device and a link never leads a write into another folder;
- the content goes to a temporary file in the target's folder, which is flushed and fsynced, and
  checked by the caller's ``verify`` where the writer cannot report its own failure (OpenEXR's
  Python binding returns normally from a write that hit a full disk);
- only then is it renamed over the target (and the folder fsynced).

A failure at any point (an exception, a full disk, Ctrl-C) removes the temporary file and leaves
the previous file at the target untouched; the error names the target and the reason.
"""

from __future__ import annotations

import contextlib
import os
import pathlib
import stat
import tempfile
import threading


class OutputError(OSError):
    """An output that could not be written; the previous file at its path is unchanged."""

    def __init__(self, path, reason: str):
        super().__init__(f"{path}: {reason}")
        self.path = pathlib.Path(path)
        self.reason = reason

    def __str__(self) -> str:
        return self.args[0]


_KINDS = ((stat.S_ISDIR, "a directory"), (stat.S_ISCHR, "a character device"), (stat.S_ISBLK, "a block device"),
          (stat.S_ISFIFO, "a FIFO"), (stat.S_ISSOCK, "a socket"))


def check_target(path) -> pathlib.Path:
    """``path`` as a Path, after checking it can be replaced: absent, or a regular file (not a link)."""
    path = pathlib.Path(path)
    try:
        st = os.lstat(path)
    except FileNotFoundError:
        return path
    except OSError as err:
        raise OutputError(path, f"cannot inspect the output path ({err.strerror})") from err
    if stat.S_ISLNK(st.st_mode):
        raise OutputError(path, "is a symbolic link; refusing to replace it (write to the link's target path instead)")
    for test, kind in _KINDS:
        if test(st.st_mode):
            raise OutputError(path, f"is {kind}, not a regular file; refusing to write over it")
    return path


def _fsync(path, directory: bool = False):
    fd = os.open(path, os.O_RDONLY | (getattr(os, "O_DIRECTORY", 0) if directory else 0))
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


@contextlib.contextmanager
def atomic_path(path, suffix: str | None = None, verify=None):
    """Yield a temporary path in the target's folder; rename it onto ``path`` on success.

    For writers that need a file name (OpenEXR, ``np.save``). The temporary file keeps
    the target's suffix unless ``suffix`` is given, since some writers choose the
    format by extension. ``verify(tmp)``, if given, runs after the writer and before the
    rename, and raises (any exception) when the written file is not what was meant.
    """
    path = check_target(path)
    tmp = _temp_beside(path, "", path.suffix if suffix is None else suffix)
    try:
        try:
            yield tmp
        except OSError as err:  # the writer's own failure (a full disk)
            raise _write_error(path, err) from err
        _install(tmp, path, verify)
        with contextlib.suppress(OSError):
            _fsync(path.parent if str(path.parent) else pathlib.Path("."), directory=True)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise


def _temp_beside(target: pathlib.Path, tag: str, suffix: str) -> pathlib.Path:
    """An empty temporary file ``.NAME.TAG…SUFFIX`` in the target's folder (which must exist)."""
    folder = target.parent if str(target.parent) else pathlib.Path(".")
    if not folder.is_dir():
        raise FileNotFoundError(f"{target}: output folder '{folder}' does not exist")
    try:
        fd, tmp = tempfile.mkstemp(prefix=f".{target.name}.{tag}", suffix=suffix, dir=folder)
    except OSError as err:
        raise OutputError(target, f"cannot create a file in '{folder}' ({err.strerror})") from err
    os.close(fd)
    return pathlib.Path(tmp)


def _write_error(target, err: OSError) -> OutputError:
    if isinstance(err, OutputError):
        return err
    return OutputError(target, f"cannot write ({err.strerror or err}); the previous file is unchanged")


#: Set by a front end's SIGINT handler (the CLI's, ``fitkit_cli.main``): an interrupt Python itself lost still
#: stops every output from being committed. (A KeyboardInterrupt raised while a garbage-collector callback runs —
#: JAX registers one — is printed as "Exception ignored" and dropped; the command would otherwise go on and
#: replace its outputs after the user pressed Ctrl-C.)
INTERRUPTED = threading.Event()


def _refuse_if_interrupted():
    if INTERRUPTED.is_set():
        raise KeyboardInterrupt("interrupted before the outputs were committed")


def _install(tmp: pathlib.Path, target: pathlib.Path, verify=None) -> None:
    """Flush ``tmp``, check it (``verify``), give it a plain file's mode and rename it over ``target``."""
    _refuse_if_interrupted()
    try:
        _fsync(tmp)
        if verify is not None:
            verify(tmp)
        # mkstemp creates 0600; give the file the mode a plain open() would (0666 minus the umask).
        os.chmod(tmp, 0o666 & ~_umask())
        check_target(target)  # nothing replaced the target with a link or a device meanwhile
        os.replace(tmp, target)
    except OSError as err:
        raise _write_error(target, err) from err


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def write_text(path, text: str) -> pathlib.Path:
    """Atomically write ``text`` (UTF-8) to ``path``."""
    with atomic_path(path) as tmp:
        tmp.write_text(text, encoding="utf-8")
    return pathlib.Path(path)


def write_bytes(path, data: bytes) -> pathlib.Path:
    """Atomically write ``data`` to ``path``."""
    with atomic_path(path) as tmp:
        tmp.write_bytes(data)
    return pathlib.Path(path)


class Staged:
    """Several outputs as one transaction: each written under a temporary name beside its target, all renamed
    into place at the end (``with Staged() as stage: …``); on an exception or Ctrl-C every temporary is removed
    and every previous output is still there.

    :meth:`file` gives the temporary path of a file output (write it with any writer, atomic or not);
    :meth:`folder` the temporary folder of a folder output (a report), which replaces the previous folder as a
    whole. The renames at the end are one ``os.replace`` per file and two renames per folder (the previous
    folder is moved aside, then removed), so an interruption can only fall between two of them.
    """

    def __init__(self):
        self._items: list[tuple[pathlib.Path, pathlib.Path, bool]] = []

    def file(self, target) -> pathlib.Path:
        target = check_target(target)
        tmp = _temp_beside(target, "staged-", target.suffix)
        self._items.append((tmp, target, False))
        return tmp

    def folder(self, target, *, replaceable=None) -> pathlib.Path:
        """A temporary folder for ``target``; an existing ``target`` must be a real directory for which
        ``replaceable(path)`` is true (default: an empty one), else it is refused untouched."""
        target = pathlib.Path(target)
        parent = target.parent if str(target.parent) else pathlib.Path(".")
        if not parent.is_dir():
            raise FileNotFoundError(f"{target}: parent folder '{parent}' does not exist")
        if os.path.lexists(target):
            if target.is_symlink() or not target.is_dir():
                raise OutputError(target, "exists and is not a folder (or is a symbolic link); refusing to replace it")
            ok = replaceable(target) if replaceable is not None else not any(target.iterdir())
            if not ok:
                raise OutputError(target, "exists and holds files fitkit did not write; refusing to replace it "
                                          "(choose a new folder)")
        try:
            tmp = pathlib.Path(tempfile.mkdtemp(prefix=f".{target.name}.staged-", dir=parent))
        except OSError as err:
            raise OutputError(target, f"cannot create a folder in '{parent}' ({err.strerror})") from err
        self._items.append((tmp, target, True))
        return tmp

    def commit(self):
        import shutil

        _refuse_if_interrupted()
        for tmp, target, is_dir in self._items:
            if is_dir:
                _fsync(tmp, directory=True)
                old = None
                if os.path.lexists(target):
                    old = pathlib.Path(tempfile.mkdtemp(prefix=f".{target.name}.old-", dir=target.parent))
                    os.rename(target, old / target.name)
                os.rename(tmp, target)
                if old is not None:
                    shutil.rmtree(old, ignore_errors=True)
            else:
                _install(tmp, target)
        self._items = []

    def abort(self):
        import shutil

        for tmp, _, is_dir in self._items:
            if is_dir:
                shutil.rmtree(tmp, ignore_errors=True)
            else:
                with contextlib.suppress(FileNotFoundError):
                    os.unlink(tmp)
        self._items = []

    def __enter__(self):
        return self

    def __exit__(self, kind, value, tb):
        if kind is None:
            try:
                self.commit()
            except BaseException:
                self.abort()
                raise
        else:
            self.abort()
        return False
