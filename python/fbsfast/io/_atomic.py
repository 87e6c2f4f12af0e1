"""Atomic file creation: write to a hidden temporary file, rename on success.

Every writer of :mod:`fbsfast.io` writes through :func:`atomic_path`: the
data goes to a hidden, uniquely named temporary file in the directory of the
final file; only when writing finished without an exception is it flushed to
disk (``fsync``) and renamed onto the final name (``os.replace``, atomic on
POSIX and Windows). An interrupted or failed write therefore never leaves a
truncated file under the final name, and an existing file is either left
untouched or replaced as a whole.
"""

from __future__ import annotations

import contextlib
import os
import secrets
import stat
from pathlib import Path
from types import TracebackType
from typing import Union

PathLike = Union[str, "os.PathLike[str]"]


def _fsync_file(path: Path) -> None:
    fd = os.open(path, os.O_RDWR)  # a writable handle: Windows needs one to flush
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def _fsync_dir(directory: Path) -> None:
    """Make the rename durable (POSIX); a no-op where directories cannot be opened."""
    try:
        fd = os.open(directory, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def refuse_existing(final: PathLike, overwrite: bool) -> Path:
    """``final`` as a Path; ``FileExistsError`` if it exists and not ``overwrite``."""
    final = Path(os.fspath(final))
    if not overwrite and os.path.lexists(final):
        raise FileExistsError(f"{final} already exists; pass overwrite=True to replace it")
    return final


class AtomicPath:
    """The context manager returned by :func:`atomic_path`.

    ``__enter__`` creates the temporary file (empty, with the permissions a
    new file gets from the umask) and returns its path; ``__exit__`` commits
    on success and aborts on any exception. :meth:`commit` and :meth:`abort`
    may also be called directly by writers that outlive one ``with`` block
    (:class:`fbsfast.io.HDF5Writer`).
    """

    def __init__(self, final: PathLike, *, overwrite: bool = True):
        self.final = Path(os.fspath(final))
        self.overwrite = overwrite
        self.tmp: Path | None = None
        self.done = False

    # ------------------------------------------------------------------
    def __enter__(self) -> Path:
        if self.tmp is not None:
            raise RuntimeError("atomic_path is not reentrant")
        refuse_existing(self.final, self.overwrite)
        directory = self.final.parent
        base = self.final.name[:180]  # leave room below NAME_MAX
        for _ in range(100):
            tmp = directory / f".{base}.{secrets.token_hex(6)}.tmp"
            try:
                fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666)
            except FileExistsError:
                continue
            os.close(fd)
            self.tmp = tmp
            return tmp
        raise FileExistsError(f"could not create a unique temporary file next to {self.final}")

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> bool:
        if exc_type is None:
            self.commit()
        else:
            self.abort()
        return False

    # ------------------------------------------------------------------
    def commit(self) -> None:
        """fsync the temporary file and rename it onto the final path."""
        if self.done:
            return
        tmp = self.tmp
        if tmp is None:
            raise RuntimeError("atomic_path was not entered")
        try:
            _fsync_file(tmp)
            if self.overwrite:
                try:  # keep the permissions of the file being replaced
                    mode = stat.S_IMODE(os.stat(self.final).st_mode)
                    os.chmod(tmp, mode)
                except OSError:
                    pass
                os.replace(tmp, self.final)
            else:
                self._link_no_clobber(tmp)
        except BaseException:
            self.abort()
            raise
        self.done = True
        _fsync_dir(self.final.parent)

    def _link_no_clobber(self, tmp: Path) -> None:
        """Rename without replacing a file that appeared since the start."""
        try:
            os.link(tmp, self.final)  # fails if the final name exists, atomically
        except FileExistsError:
            raise FileExistsError(f"{self.final} already exists; pass overwrite=True to replace it") from None
        except OSError:  # no hard links on this file system
            if os.path.lexists(self.final):
                raise FileExistsError(f"{self.final} already exists; pass overwrite=True to replace it") from None
            os.replace(tmp, self.final)
            return
        os.unlink(tmp)

    def abort(self) -> None:
        """Remove the temporary file; the final path is left as it was."""
        if self.done:
            return
        self.done = True
        if self.tmp is not None:
            with contextlib.suppress(FileNotFoundError):
                os.unlink(self.tmp)


def atomic_path(final: PathLike, *, overwrite: bool = True) -> AtomicPath:
    """A context manager yielding a temporary path next to ``final``.

    On success the temporary file is fsynced and renamed onto ``final``; on
    any exception (including ``KeyboardInterrupt``) it is removed and an
    existing ``final`` is left untouched. With ``overwrite=False`` an
    existing ``final`` raises ``FileExistsError`` — on entry, and again at
    the rename should the file have appeared in the meantime::

        with atomic_path(path) as tmp:
            write_everything_to(tmp)
    """
    return AtomicPath(final, overwrite=overwrite)
