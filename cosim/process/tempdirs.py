"""Directories of a run: owner-tagged temporary names, the user's umask, leftovers of dead runs,
atomic replacement and one writer per output directory.

Every temporary directory or file of ours is named ``PREFIX + "<pid>.<host>-<random>"``
(:func:`make_dir`), so a later run can tell whose it is: :func:`remove_dead` removes only the
entries whose owner ran on this host and is no longer alive (a killed run), never those of a
running process.  Directories are created with ``os.mkdir(path, 0o777)``, files get
``0o666``, both less the process umask (``tempfile.mkdtemp``/``mkstemp`` would give 0700/0600).

:func:`replace_dir` puts a complete new directory in the place of an old one in one
``renameat2(RENAME_EXCHANGE)`` system call, so at every moment either the old or the new
complete directory is visible under its name; where the file system refuses the exchange it
falls back to two renames, and a run killed between them is repaired by the next run (the old
directory, kept under ``.NAME.old-<owner>``, is renamed back).  :class:`OutputLock` keeps a
second writer away from an output directory while a run writes it (``flock`` on
``.NAME.lock`` next to it: released by the kernel when its owner dies, however it dies).

A directory that cannot be renamed (a mount point: ``rename`` gives EBUSY) is updated in place
by :func:`replace_in_place`: file by file, each one atomically, the file named last (a manifest)
removed first and written last, so that its presence marks a complete set.  Its temporary
entries inside the directory are named ``PART_PREFIX<pid>.<host>-<random>`` and cleaned by
:func:`repair_dir` like the others.
"""
from __future__ import annotations

import ctypes
import errno
import fcntl
import os
import re
import secrets
import shutil
import socket
import tempfile
import threading
from pathlib import Path

__all__ = ["owner_tag", "make_dir", "make_file", "remove_dead", "file_mode", "replace_dir",
           "repair_dir", "replace_in_place", "is_mount", "OutputLock", "OutputBusy",
           "clean_temp_leftovers", "multiprocessing_tempdir", "TEMP_PREFIXES", "PART_PREFIX"]

#: prefixes of our temporary directories in $TMPDIR (extracted FMUs, FMU builds, matplotlib
#: configuration when HOME is read-only, study workers, a scenario changed by --set,
#: multiprocessing's sockets)
TEMP_PREFIXES = ("modalcat-fmus-", "modalcat-build-", "modalcat-mpl-", "modalcat-worker-",
                 "modalcat-set-", "modalcat-mp-")
#: prefix of our temporary entries inside a directory updated in place (replace_in_place)
PART_PREFIX = ".modalcat-part-"
_umask_lock = threading.Lock()


def _host() -> str:
    return re.sub(r"[^A-Za-z0-9_.]", "_", socket.gethostname()) or "localhost"


def owner_tag(pid: int | None = None) -> str:
    """``<pid>.<host>`` of this process (or of ``pid`` on this host): characters that need no
    quoting in a file URI (pythonfmu 0.7 FMUs crash under a path with ``%``, ``#``, ``@`` ...)."""
    return f"{os.getpid() if pid is None else pid}.{_host()}"


def _umask() -> int:
    with _umask_lock:
        mask = os.umask(0)
        os.umask(mask)
    return mask


def file_mode() -> int:
    """Mode of a new file under the process umask (0o666 & ~umask)."""
    return 0o666 & ~_umask()


def make_dir(parent: str | os.PathLike, prefix: str) -> Path:
    """A new directory ``parent/PREFIX<pid>.<host>-<random>``, mode 0o777 less the umask."""
    for _ in range(100):
        path = Path(parent) / f"{prefix}{owner_tag()}-{secrets.token_hex(4)}"
        try:
            os.mkdir(path, 0o777)
            return path
        except FileExistsError:
            continue
    raise FileExistsError(errno.EEXIST, "no free temporary name", str(Path(parent) / prefix))


def make_file(parent: str | os.PathLike, prefix: str) -> Path:
    """A new empty file ``parent/PREFIX<pid>.<host>-<random>``, mode 0o666 less the umask."""
    for _ in range(100):
        path = Path(parent) / f"{prefix}{owner_tag()}-{secrets.token_hex(4)}"
        try:
            os.close(os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666))
            return path
        except FileExistsError:
            continue
    raise FileExistsError(errno.EEXIST, "no free temporary name", str(Path(parent) / prefix))


def _owner_pid(name: str, prefix: str) -> int | None:
    """PID encoded in ``name`` (``PREFIX<pid>.<host>-<random>``) if it ran on this host."""
    if not name.startswith(prefix):
        return None
    owner, sep, _rand = name[len(prefix):].rpartition("-")
    pid, at, host = owner.partition(".")
    if not (sep and at and pid.isdigit() and host == _host()):
        return None
    return int(pid)


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True     # exists, owned by someone else
    return True


def _remove(path: Path) -> None:
    if path.is_dir() and not path.is_symlink():
        shutil.rmtree(path, ignore_errors=True)
    else:
        try:
            path.unlink()
        except OSError:
            pass


def remove_dead(parent: str | os.PathLike, prefix: str, keep=None) -> list[Path]:
    """Remove the entries ``parent/PREFIX<pid>.<host>-*`` whose owner process is dead (not this
    process, not a live one, not another host's).  ``keep(path)`` returning True spares one (it
    may have moved it).  Returns the removed paths; errors are ignored (nothing to clean)."""
    removed = []
    try:
        entries = list(os.scandir(parent))
    except OSError:
        return removed
    for entry in entries:
        pid = _owner_pid(entry.name, prefix)
        if pid is None or pid == os.getpid() or _alive(pid):
            continue
        path = Path(entry.path)
        if keep is not None and keep(path):
            continue
        _remove(path)
        removed.append(path)
    return removed


def clean_temp_leftovers() -> list[Path]:
    """Remove the temporary directories of dead runs from $TMPDIR (see TEMP_PREFIXES)."""
    tmp = tempfile.gettempdir()
    return [p for prefix in TEMP_PREFIXES for p in remove_dead(tmp, prefix)]


def multiprocessing_tempdir() -> Path | None:
    """Give multiprocessing an owner-tagged temporary directory of ours,
    ``$TMPDIR/modalcat-mp-<pid>.<host>-*``, instead of its ``pymp-*`` (forkserver and listener
    sockets), which a killed process leaves for ever: ours is removed at exit, and by the next
    run if this process was killed (clean_temp_leftovers).  Returns the directory (the one
    already in use, if multiprocessing made its own before), or None where $TMPDIR is too long
    a path for it."""
    from multiprocessing import process, util
    config = process.current_process()._config
    base, prefix = tempfile.gettempdir(), "modalcat-mp-"
    # its sockets ("listener-<8 random>") must fit in an AF_UNIX address (108 bytes): under a
    # longer path multiprocessing keeps its own pymp-* (shorter by the owner tag)
    fits = len(os.fsencode(base)) + len(prefix) + len(owner_tag()) + 10 + 18 < 100
    if config.get("tempdir") is None and fits:
        path = make_dir(base, prefix)
        config["tempdir"] = str(path)
        util.Finalize(None, shutil.rmtree, args=(str(path), True), exitpriority=-100)
    return Path(config["tempdir"]) if config.get("tempdir") else None


# --------------------------------------------------------------------------- atomic replacement

_AT_FDCWD = -100
_RENAME_NOREPLACE, _RENAME_EXCHANGE = 1, 2
_renameat2 = None


def _rename2(src: Path, dst: Path, flags: int) -> bool:
    """renameat2(src, dst, flags); False where the system or file system lacks it."""
    global _renameat2
    if _renameat2 is None:
        try:
            fn = ctypes.CDLL(None, use_errno=True).renameat2
            fn.argtypes = [ctypes.c_int, ctypes.c_char_p, ctypes.c_int, ctypes.c_char_p,
                           ctypes.c_uint]
            fn.restype = ctypes.c_int
            _renameat2 = fn
        except (OSError, AttributeError):
            _renameat2 = False
    if _renameat2 is False:
        return False
    if _renameat2(_AT_FDCWD, os.fsencode(src), _AT_FDCWD, os.fsencode(dst), flags) == 0:
        return True
    err = ctypes.get_errno()
    if err in (errno.EINVAL, errno.ENOSYS, errno.ENOTSUP, errno.EOPNOTSUPP):
        return False
    raise OSError(err, os.strerror(err), str(dst))


def _old_name(dst: Path) -> str:
    return f".{dst.name}.old-"


def replace_dir(new: Path, dst: Path) -> None:
    """Put the complete directory ``new`` at ``dst`` (a sibling), replacing what is there.

    One RENAME_EXCHANGE (then the old directory, now at ``new``, is removed), or a
    RENAME_NOREPLACE when ``dst`` does not exist; elsewhere two renames through
    ``.NAME.old-<owner>`` (see :func:`repair_dir`)."""
    if os.path.lexists(dst):
        if _rename2(new, dst, _RENAME_EXCHANGE):
            _remove(new)                   # the old results, now under the temporary name
            return
        old = make_dir(dst.parent, _old_name(dst))
        try:
            os.replace(dst, old / dst.name)    # fallback: a kill from here ...
        except OSError:
            old.rmdir()                    # nothing moved (EBUSY: dst is a mount point)
            raise
        os.replace(new, dst)               # ... to here is repaired by repair_dir
        _remove(old)
        return
    if not _rename2(new, dst, _RENAME_NOREPLACE):
        os.rename(new, dst)                # no renameat2: dst missing, rename(2) is atomic


def repair_dir(dst: Path) -> None:
    """Clean the leftovers of dead runs next to ``dst`` (``.NAME.tmp-*``, ``.NAME.old-*``);
    a dead run's old results are renamed back to ``dst`` if it is missing."""
    def restore(old: Path) -> bool:
        inner = old / dst.name
        if not os.path.lexists(dst) and inner.is_dir():
            os.replace(inner, dst)
        return False
    remove_dead(dst.parent, f".{dst.name}.tmp-")
    remove_dead(dst.parent, _old_name(dst), keep=restore)
    if dst.is_dir():
        remove_dead(dst, PART_PREFIX)


def is_mount(path: Path) -> bool:
    """True if ``path`` is a mount point (its parent is on another device, or it is /)."""
    try:
        return os.path.ismount(path)
    except OSError:
        return False


def replace_in_place(new: Path, dst: Path, last: str, stale=()) -> None:
    """Update the existing directory ``dst`` from the files of ``new`` without renaming ``dst``
    (a mount point): every file of ``new`` is renamed over its namesake in ``dst`` (copied to a
    ``PART_PREFIX`` sibling first when ``new`` is on another mount: EXDEV), each atomically; the
    file ``last`` is removed first and put last, so it is present only over a complete set.
    ``stale``: names of older files of ours to remove when they are not in the new set.
    ``new`` is removed at the end."""
    names = sorted(p.name for p in new.iterdir() if p.name != last)
    try:
        os.unlink(dst / last)
    except FileNotFoundError:
        pass

    def put(name):
        try:
            os.replace(new / name, dst / name)
            return
        except OSError as exc:      # another mount, even of the same file system
            if exc.errno != errno.EXDEV:
                raise
        part = dst / f"{PART_PREFIX}{owner_tag()}-{secrets.token_hex(4)}"
        try:
            shutil.copyfile(new / name, part)
            with open(part, "rb") as fh:
                os.fsync(fh.fileno())
            os.replace(part, dst / name)
        except BaseException:
            _remove(part)
            raise

    for name in names:
        put(name)
    for name in set(stale) - set(names) - {last}:
        try:
            os.unlink(dst / name)
        except FileNotFoundError:
            pass
    if (new / last).exists():
        put(last)
    _remove(new)


# --------------------------------------------------------------------------- one writer

class OutputBusy(OSError):
    """Another live process holds the output directory's lock."""


class OutputLock:
    """Exclusive, non-blocking lock on ``dst`` (file ``.NAME.lock`` beside it, removed on
    release).  ``acquire()`` raises OutputBusy if another process holds it."""

    #: the lock file inside a directory that is a mount point (its parent may not be ours)
    INSIDE = ".modalcat.lock"

    def __init__(self, dst: str | os.PathLike):
        self.dst = Path(dst)
        self.path = (self.dst / self.INSIDE if is_mount(self.dst)
                     else self.dst.parent / f".{self.dst.name}.lock")
        self._fd = None

    def acquire(self) -> "OutputLock":
        while True:
            fd = os.open(self.path, os.O_RDWR | os.O_CREAT, file_mode())
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                holder = os.pread(fd, 64, 0).decode(errors="replace").strip() or "?"
                os.close(fd)
                raise OutputBusy(errno.EBUSY, f"being written by another run ({holder})",
                                 str(self.dst)) from None
            try:
                same = os.stat(self.path).st_ino == os.fstat(fd).st_ino
            except FileNotFoundError:
                same = False
            if same:   # not a lock file its previous owner removed meanwhile
                os.ftruncate(fd, 0)
                os.pwrite(fd, f"pid {owner_tag()}".encode(), 0)
                self._fd = fd
                return self
            os.close(fd)

    def release(self) -> None:
        if self._fd is not None:
            try:
                os.unlink(self.path)
            except OSError:
                pass
            os.close(self._fd)
            self._fd = None

    def __enter__(self) -> "OutputLock":
        return self if self._fd is not None else self.acquire()

    def __exit__(self, *exc) -> None:
        self.release()
