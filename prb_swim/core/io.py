"""The one input and output policy: bounded reads of regular files, atomic and all-or-none writes.

**Inputs.** :func:`read_bytes` / :func:`read_text` read a *regular* file (a directory, FIFO, device
or socket is refused without blocking on it) of at most ``max_bytes``; text may start with a UTF-8
byte-order mark. :func:`check_depth` bounds the nesting of parsed TOML/JSON.

**Outputs.** :func:`atomic_path` writes to a temporary file next to the target and renames it over
the target on success. Every output must be a regular file or not exist (:func:`check_outputs`
refuses a directory, a character device, a FIFO, a socket, or a symlink to one, e.g.
``/proc/self/fd/1``); no output may be an input of the same command or another of its outputs
(resolved paths and inodes are compared); every output directory must exist and be writable, checked
before any work. Inside :func:`transaction` the renames wait until the block ends without an error,
so a command writes all its outputs or none. Temporary files are named after their output
(``.NAME.prb-tmp-PID-XXXX``): they are removed on an exception, on SIGINT, and on SIGTERM/SIGHUP once
:func:`cleanup_on_signals` is installed (the CLI does), and one left by a killed run (SIGKILL) is
removed by the next write of the same output. Messages name the user's path, never the temporary one.

Tables (CSV) are read and written by :mod:`prb_swim.core.tables`, which goes through these.
"""
from __future__ import annotations

import contextlib
import glob
import os
import signal
import stat
import tempfile

from prb_swim.core.errors import InputError

__all__ = ["DATA_DIR", "REPO_DIR", "MAX_TEXT_BYTES", "MAX_NESTING", "atomic_path", "atomic_write_text",
           "check_output_dirs", "check_outputs", "read_bytes", "read_text", "check_depth", "transaction",
           "cleanup_on_signals", "Terminated", "file_kind"]

#: The package's built-in data (specs, paper tables): ``prb_swim/data``.
DATA_DIR = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "data")
#: The source checkout's root (``models/`` lives there), when run from a checkout.
REPO_DIR = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

#: Largest spec, sweep file or fit record read [bytes] (a spec is a few kB).
MAX_TEXT_BYTES = 16 * 1024 * 1024
#: Deepest nesting of tables/lists accepted in a TOML or JSON input (a spec nests 4 deep).
MAX_NESTING = 32

_TMP_TAG = ".prb-tmp-"
_live: set = set()          # temporary files this process has open (removed on SIGTERM/SIGHUP)
_staged: list = []          # transaction stack: lists of [tmp, target, user path]
_scratch: set = set()       # real paths of scratch directories (their files are written at once)


# ---------------------------------------------------------------------------------------- inputs
def file_kind(mode: int) -> str:
    """What a non-regular file is, for messages ("a directory", "a FIFO", ...)."""
    for test, name in ((stat.S_ISDIR, "a directory"), (stat.S_ISFIFO, "a FIFO"), (stat.S_ISCHR, "a character device"),
                       (stat.S_ISBLK, "a block device"), (stat.S_ISSOCK, "a socket")):
        if test(mode):
            return name
    return "not a regular file"


def read_bytes(path, what: str = "file", max_bytes: int = MAX_TEXT_BYTES, missing: str | None = None) -> bytes:
    """The bytes of the regular file ``path``, at most ``max_bytes``.

    InputError naming the file if it is missing, unreadable, not a regular file (a directory, FIFO,
    device: refused without reading or blocking) or larger than ``max_bytes``. ``missing`` names the
    file in the message for a missing one (default ``what``)."""
    path = os.fspath(path)
    try:
        fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK | getattr(os, "O_CLOEXEC", 0))
    except FileNotFoundError:
        raise InputError(f"{path}: no such {missing or what}") from None
    except IsADirectoryError:
        raise InputError(f"{path}: is a directory, not a {what}") from None
    except OSError as e:
        raise InputError(f"{path}: cannot read the {what} ({e.strerror})") from None
    try:
        st = os.fstat(fd)
        if not stat.S_ISREG(st.st_mode):
            kind = file_kind(st.st_mode)
            raise InputError(f"{path}: is {kind}, not a regular file ({what}s are read from regular files)"
                             if kind.startswith("a ") else f"{path}: not a regular file")
        if st.st_size > max_bytes:
            raise InputError(f"{path}: {st.st_size} bytes, more than the {max_bytes} a {what} may have")
        os.set_blocking(fd, True)
        with os.fdopen(fd, "rb", closefd=True) as fh:
            fd = -1
            data = fh.read(max_bytes + 1)
    except OSError as e:
        raise InputError(f"{path}: cannot read the {what} ({e.strerror})") from None
    finally:
        if fd >= 0:
            os.close(fd)
    if len(data) > max_bytes:
        raise InputError(f"{path}: more than the {max_bytes} bytes a {what} may have")
    return data


def read_text(path, what: str = "file", max_bytes: int = MAX_TEXT_BYTES, missing: str | None = None) -> str:
    """The UTF-8 text of ``path`` (a leading byte-order mark dropped), read by :func:`read_bytes`."""
    try:
        return read_bytes(path, what, max_bytes, missing).decode("utf-8-sig")
    except UnicodeDecodeError as e:
        raise InputError(f"{os.fspath(path)}: not UTF-8 text (byte {e.start}); is it a {what}?") from None


def check_depth(data, where: str, limit: int = MAX_NESTING) -> None:
    """InputError naming ``where`` if ``data`` (parsed TOML/JSON) nests lists/dicts deeper than ``limit``."""
    stack = [(data, 1)]
    while stack:
        v, d = stack.pop()
        if isinstance(v, dict):
            v = list(v.values())
        elif not isinstance(v, (list, tuple)):
            continue
        if d > limit:
            raise InputError(f"{where}: nested deeper than {limit} levels")
        stack.extend((x, d + 1) for x in v if isinstance(x, (dict, list, tuple)))


# --------------------------------------------------------------------------------------- outputs
def _identity(path: str):
    """(resolved path, (device, inode) or None) of ``path``."""
    real = os.path.realpath(path)
    try:
        st = os.stat(real)
        return real, (st.st_dev, st.st_ino)
    except OSError:
        return real, None


def _check_one_output(p: str) -> None:
    try:
        lst = os.lstat(p)
    except FileNotFoundError:
        lst = None
    except OSError as e:
        raise InputError(f"{p}: cannot use as an output ({e.strerror})") from None
    if lst is not None and stat.S_ISLNK(lst.st_mode):
        special = _special_link(p)
        if special:
            raise InputError(f"{p}: is a symlink to {special}; an output must be a regular file or not exist")
    if lst is not None:
        try:
            st = os.stat(p)
        except OSError:
            st = None          # a dangling symlink: refused below (we would replace the link)
        if st is None or not stat.S_ISREG(st.st_mode):
            kind = "a dangling symlink" if st is None else file_kind(st.st_mode)
            via = f" (a symlink to {os.path.realpath(p)})" if stat.S_ISLNK(lst.st_mode) else ""
            raise InputError(f"{p}: is {kind}{via}; an output must be a regular file or not exist")
    d = os.path.dirname(os.path.realpath(p))
    if not os.path.isdir(d):
        raise InputError(f"{p}: output directory {os.path.dirname(os.path.abspath(p))} does not exist")
    if not os.access(d, os.W_OK | os.X_OK):
        raise InputError(f"{p}: output directory {d} is not writable")


_SPECIAL_ROOTS = ("/proc/", "/dev/", "/sys/")


def _special_link(p: str) -> str:
    """The target of the symlink chain at ``p`` that lies in /proc, /dev or /sys ("" if none): such a
    link (``/proc/self/fd/1``, ``/dev/stdout``) names a stream or device, never a file to replace."""
    for _ in range(40):
        if not os.path.islink(p):
            return ""
        target = os.path.join(os.path.dirname(os.path.abspath(p)), os.readlink(p))
        target = os.path.normpath(target)
        if target.startswith(_SPECIAL_ROOTS):
            return target
        p = target
    return ""


def check_output_dirs(*paths) -> None:
    """The output policy for ``paths`` (None skipped) alone: see :func:`check_outputs`."""
    check_outputs(*paths)


def check_outputs(*paths, inputs=()) -> None:
    """Refuse, before any work, outputs the command could not write or must not overwrite.

    Each of ``paths`` (None skipped) must be a regular file or not exist, in an existing writable
    directory; no two may be the same file, and none may be one of ``inputs`` (the files the command
    reads). Paths are compared resolved (symlinks, ``..``) and by inode. InputError names the path."""
    given = [os.fspath(p) for p in paths if p]
    ins = {}
    for q in inputs:
        if q:
            real, ino = _identity(os.fspath(q))
            ins[real] = os.fspath(q)
            if ino is not None:
                ins[ino] = os.fspath(q)
    seen: dict = {}
    for p in given:
        _check_one_output(p)
        real, ino = _identity(p)
        for k in (real, ino):
            if k is None:
                continue
            if k in ins:
                raise InputError(f"{p}: is also an input of this command ({ins[k]}); writing it would destroy "
                                 "the input, give another output path")
            if k in seen:
                raise InputError(f"{p}: given as two outputs of one command ({seen[k]} and {p})")
        seen[real] = p
        if ino is not None:
            seen[ino] = p
        _remove_stale(real)


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def _remove_stale(target: str) -> None:
    """Remove temporary files of ``target`` left by runs that no longer exist (killed with SIGKILL)."""
    d, base = os.path.split(target)
    for tmp in glob.glob(os.path.join(glob.escape(d), glob.escape(f".{base}{_TMP_TAG}") + "*")):
        rest = os.path.basename(tmp)[len(base) + 1 + len(_TMP_TAG):]
        pid = rest.split("-", 1)[0]
        if pid.isascii() and pid.isdigit() and int(pid) != os.getpid() and not _pid_alive(int(pid)):
            with contextlib.suppress(OSError):
                os.remove(tmp)


def _remove(tmp: str) -> None:
    _live.discard(tmp)
    with contextlib.suppress(OSError):
        os.remove(tmp)


@contextlib.contextmanager
def atomic_path(path: str, suffix: str = "", *, immediate: bool = False):
    """Yield a temporary path in ``path``'s directory; on success rename it to ``path``.

    The output policy (:func:`check_outputs`) is applied first; a symlink to a regular file is
    written through (the link stays). On any exception the temporary file is removed and ``path``
    is left untouched; an OSError while writing becomes an InputError naming ``path``. Inside a
    :func:`transaction` the rename waits for the transaction's end, unless ``immediate`` (a file
    that must be on disk at once, such as a sweep's resumable results)."""
    path = os.fspath(path)
    _check_one_output(path)
    target = os.path.realpath(path)
    _remove_stale(target)
    d, base = os.path.split(target)
    try:
        fd, tmp = tempfile.mkstemp(prefix=f".{base}{_TMP_TAG}{os.getpid()}-",
                                   suffix=suffix or os.path.splitext(path)[1], dir=d)
    except OSError as e:
        raise InputError(f"{path}: cannot write ({e.strerror})") from None
    os.close(fd)
    _live.add(tmp)
    # mkstemp creates the file 0600; give the output the mode a plain open() would (0666 & ~umask)
    umask = os.umask(0)
    os.umask(umask)
    os.chmod(tmp, 0o666 & ~umask)
    try:
        try:
            yield tmp
        except OSError as e:
            if e.filename in (tmp, None) or e.filename2 == tmp:
                raise InputError(f"{path}: cannot write ({e.strerror or e})") from None
            raise
        if _staged and not immediate and not _in_scratch(target):
            txn = _staged[-1]
            for item in [x for x in txn if x[1] == target]:   # written twice: the later one counts
                txn.remove(item)
                _remove(item[0])
            txn.append([tmp, target, path])
            return
        try:
            os.replace(tmp, target)
        except OSError as e:
            raise InputError(f"{path}: cannot write ({e.strerror})") from None
        _live.discard(tmp)
    except BaseException:
        _remove(tmp)
        raise


def _in_scratch(target: str) -> bool:
    return any(target.startswith(s + os.sep) for s in _scratch)


@contextlib.contextmanager
def scratch_dir(prefix: str = "prb_swim_"):
    """A temporary directory (removed at the end) for intermediate files a command reads back, such as
    a figure embedded in a report: files written there by :func:`atomic_path` land at once, even inside
    a :func:`transaction`."""
    with tempfile.TemporaryDirectory(prefix=prefix) as tmp:
        real = os.path.realpath(tmp)
        _scratch.add(real)
        try:
            yield tmp
        finally:
            _scratch.discard(real)


def pending(path) -> str:
    """The file that holds ``path``'s content now: inside a :func:`transaction`, the staged temporary
    file of an output written but not yet renamed into place; otherwise ``path`` itself."""
    target = os.path.realpath(os.fspath(path))
    for txn in reversed(_staged):
        for tmp, tgt, _ in reversed(txn):
            if tgt == target:
                return tmp
    return os.fspath(path)


@contextlib.contextmanager
def transaction():
    """All or none: the outputs written by :func:`atomic_path` inside the block are renamed into place
    only when the block ends without an exception; otherwise their temporary files are removed."""
    txn: list = []
    _staged.append(txn)
    try:
        yield
    except BaseException:
        _staged.remove(txn)
        for tmp, _, _ in txn:
            _remove(tmp)
        raise
    _staged.remove(txn)
    try:
        while txn:
            tmp, target, path = txn[0]
            try:
                os.replace(tmp, target)
            except OSError as e:
                raise InputError(f"{path}: cannot write ({e.strerror})") from None
            _live.discard(tmp)
            txn.pop(0)
    finally:
        for tmp, _, _ in txn:
            _remove(tmp)


class Terminated(KeyboardInterrupt):
    """SIGTERM or SIGHUP arrived (raised in the main thread, so every ``with`` block cleans up)."""

    def __init__(self, signum: int):
        self.signum = signum
        super().__init__(signal.Signals(signum).name)


def _on_signal(signum, frame):
    raise Terminated(signum)


@contextlib.contextmanager
def cleanup_on_signals():
    """Within the block SIGTERM and SIGHUP raise :class:`Terminated`, as SIGINT raises
    KeyboardInterrupt, so temporary files are removed and nothing half-written is left; the previous
    handlers are restored after. Only in the main thread (elsewhere the block changes nothing)."""
    saved = {}
    try:
        for sig in (signal.SIGTERM, signal.SIGHUP):
            saved[sig] = signal.signal(sig, _on_signal)
    except ValueError:          # not the main thread
        pass
    try:
        yield
    finally:
        for sig, old in saved.items():
            signal.signal(sig, old)


def atomic_write_text(path: str, text: str) -> None:
    with atomic_path(path) as tmp:
        with open(tmp, "w", encoding="utf-8") as fh:
            fh.write(text)
