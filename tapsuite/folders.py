"""Output folders of the commands that write one (``analyze``, ``compare``, ``sweep``,
``settle --force``): refused when they hold something, replaced only when the new one is
complete.

:class:`StagedFolder` is the one rule (docs/running.md, "Output folders"):

* ``-o DIR`` that is a regular file, or lies under one, or cannot be written, is bad input
  (:class:`OutputLocationError`, exit 2) before any work;
* an existing, non-empty ``DIR`` is refused without ``force`` (exit 2, naming the folder);
* the command writes into a hidden folder ``.DIR.tmp-PID`` beside ``DIR``; only when it has
  finished is that folder moved into place (``DIR`` itself, when it is missing or empty;
  else ``DIR`` is first moved aside to ``.DIR.old-PID``, the new folder takes its name, and
  the old one is removed). A failure, Ctrl-C or SIGTERM before that removes the hidden
  folder and leaves ``DIR`` exactly as it was; a SIGKILL leaves the hidden folder, which the
  next command on ``DIR`` removes (its process is gone).
"""

from __future__ import annotations

import errno
import os
import shutil
from pathlib import Path

__all__ = ["OutputLocationError", "StagedFolder", "os_error_message", "INPUT_ERRNOS"]

#: OS errors that say the user's path is unusable (bad input, exit 2); any other OS error
#: (disk full, I/O error) is a failure while running (exit 1).
INPUT_ERRNOS = {errno.EACCES, errno.EPERM, errno.EROFS, errno.ENOTDIR, errno.EISDIR, errno.EEXIST,
                errno.ENAMETOOLONG, errno.ENOENT, errno.ELOOP}


class OutputLocationError(ValueError):
    """An output that cannot be used (exists as a file, read-only, not empty, ...): exit 2."""


def os_error_message(exc: OSError) -> str:
    where = exc.filename if exc.filename is not None else "a file"
    cause = exc.strerror or str(exc)
    if exc.errno in (errno.EACCES, errno.EPERM, errno.EROFS):
        hint = "choose a writable location, or fix its permissions"
    elif exc.errno == errno.ENOSPC or exc.errno == errno.EDQUOT:
        hint = "free some space or write elsewhere"
    elif exc.errno in (errno.ENOTDIR, errno.EEXIST):
        hint = "a path component is an existing file: choose another name"
    else:
        hint = "check the path and the disk"
    return f"cannot write {where}: {cause}; {hint}"


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def _pid_of(p: Path) -> int | None:
    try:
        return int(p.name.rsplit("-", 1)[1])
    except (IndexError, ValueError):
        return None


class StagedFolder:
    """``with StagedFolder(path, force=..., flag="-o") as work: ...write into work...``.

    The block writes into ``work`` (the hidden folder); leaving it normally moves ``work``
    into place, leaving it by an exception removes ``work`` (and any parent folders this
    command created) and re-raises.
    """

    def __init__(self, path: str | os.PathLike, *, force: bool = False, flag: str = "-o",
                 what: str = "the report"):
        self.path = Path(path)
        self.force = bool(force)
        self.flag = flag
        self.what = what
        self.work: Path | None = None
        self._created: list[Path] = []

    # ---------------------------------------------------------------- checks
    def _fail(self, exc: OSError) -> None:
        msg = f"{self.flag} {self.path}: " + os_error_message(exc)
        if exc.errno in INPUT_ERRNOS:
            raise OutputLocationError(msg) from None
        raise RuntimeError(msg) from None

    def _clean_stale(self) -> None:
        """Hidden folders of killed commands on this path: remove what they left."""
        parent = self.path.parent
        if not parent.is_dir():
            return
        name = self.path.name
        for p in list(parent.glob(f".{name}.tmp-*")) + list(parent.glob(f".{name}.old-*")):
            pid = _pid_of(p)
            if pid is None or pid == os.getpid() or _alive(pid):
                continue
            if p.name.startswith(f".{name}.old-") and not self.path.exists():
                os.replace(p, self.path)  # killed between the two renames: the old folder returns
                continue
            shutil.rmtree(p, ignore_errors=True)

    def open(self) -> Path:
        out = self.path
        if out.exists() and not out.is_dir():
            raise OutputLocationError(
                f"{self.flag} {out}: exists and is not a directory; {self.flag} names the folder "
                f"{self.what} is written into (created if missing): choose another name or remove the file")
        for p in out.parents:
            if p.exists():
                if not p.is_dir():
                    raise OutputLocationError(f"{self.flag} {out}: {p} is an existing file, not a folder: "
                                              "choose another name")
                break
        self._clean_stale()
        if out.is_dir():
            try:
                entries = next(os.scandir(out), None) is not None
            except OSError as exc:
                exc.filename = str(out)
                self._fail(exc)
            if entries and not self.force:
                raise OutputLocationError(
                    f"{self.flag} {out}: the folder exists and is not empty; pass --force to replace it "
                    "(the old folder stays as it is until the new one is complete), or choose another "
                    f"{self.flag}")
        self._created = [p for p in (out, *out.parents) if not p.exists()][1:]  # parents only
        work = out.parent / f".{out.name}.tmp-{os.getpid()}"
        probe = None
        try:
            out.parent.mkdir(parents=True, exist_ok=True)
            if out.is_dir():  # it is replaced at the end: it must be writable now, not then
                probe = out / f".tapsuite-write-test-{os.getpid()}"
                try:
                    probe.write_bytes(b"")
                except OSError as exc:
                    exc.filename = str(out)
                    raise
                probe.unlink()
            if work.exists():
                shutil.rmtree(work)
            work.mkdir()
            probe = work / ".tapsuite-write-test"
            probe.write_bytes(b"")
            probe.unlink()
        except OSError as exc:
            shutil.rmtree(work, ignore_errors=True)
            self._drop_created()
            if exc.filename is None or str(exc.filename) in (str(work), str(probe)):
                exc.filename = str(out)
            self._fail(exc)
        self.work = work
        return work

    # ---------------------------------------------------------------- the end
    def _drop_created(self) -> None:
        for p in self._created:  # deepest first
            try:
                p.rmdir()
            except OSError:
                return

    def discard(self) -> None:
        if self.work is not None:
            shutil.rmtree(self.work, ignore_errors=True)
            self.work = None
        self._drop_created()

    def commit(self) -> Path:
        """Move the finished folder into place; returns the final path."""
        work, out = self.work, self.path
        assert work is not None, "commit() before open()"
        try:
            if out.is_dir() and next(os.scandir(out), None) is not None:
                old = out.parent / f".{out.name}.old-{os.getpid()}"
                os.replace(out, old)
                try:
                    os.replace(work, out)
                except OSError:
                    os.replace(old, out)  # put the old folder back before reporting
                    raise
                shutil.rmtree(old, ignore_errors=True)
            else:
                try:
                    os.replace(work, out)  # onto a missing or empty folder
                except OSError as exc:
                    if exc.errno not in (errno.EBUSY, errno.EXDEV, errno.EPERM, errno.EACCES) or not out.is_dir():
                        raise
                    for child in work.iterdir():  # e.g. an empty mount point: move the contents
                        os.replace(child, out / child.name)
                    work.rmdir()
        except OSError as exc:
            self.discard()
            exc.filename = str(out)
            self._fail(exc)
        self.work = None
        return out

    def __enter__(self) -> Path:
        return self.open()

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is None:
            self.commit()
        else:
            self.discard()
