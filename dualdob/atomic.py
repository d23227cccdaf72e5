"""Atomic output files: write to a temporary file beside the target, then rename.

A failed or interrupted command therefore never leaves a partial output file.
"""

from __future__ import annotations

import contextlib
import errno
import json
import os
import tempfile
from pathlib import Path
from typing import Any, Iterator

from .errors import DualdobInputError

__all__ = ["atomic_path", "write_text_atomic", "write_json_atomic", "storage_error_message",
           "STORAGE_ERRNOS"]


@contextlib.contextmanager
def atomic_path(target: str | os.PathLike[str], *, suffix: str = "") -> Iterator[Path]:
    """Yield a temporary path in the target's folder; rename it onto ``target`` on success.

    Parameters
    ----------
    target : path-like
        Final output path.
    suffix : str, optional
        Suffix of the temporary file (some writers, e.g. matplotlib, infer the format from it).

    Raises
    ------
    DualdobInputError
        If the target folder does not exist or is not writable, or the storage fails while the
        file is written or renamed (disk full, quota, read-only, I/O error): the temporary file
        is removed and the message names the target.
    """
    target = Path(target)
    folder = target.parent if str(target.parent) else Path(".")
    if not folder.is_dir():
        raise DualdobInputError(
            f"cannot write {target}: folder {folder} does not exist; create it or choose another path"
        )
    try:
        fd, tmp = tempfile.mkstemp(prefix=f".{target.name}.", suffix=suffix or target.suffix, dir=folder)
    except OSError as exc:
        raise DualdobInputError(f"cannot write {target}: {exc.strerror}; choose a writable path") from exc
    os.close(fd)
    tmp_path = Path(tmp)
    # mkstemp creates the file 0600; give the result the permissions a plain open() would.
    umask = os.umask(0)
    os.umask(umask)
    os.chmod(tmp_path, 0o666 & ~umask)
    try:
        yield tmp_path
        os.replace(tmp_path, target)
    except OSError as exc:
        with contextlib.suppress(OSError):
            tmp_path.unlink()
        if exc.errno in STORAGE_ERRNOS:
            raise DualdobInputError(storage_error_message(target, exc)) from None
        raise
    except BaseException:
        with contextlib.suppress(OSError):
            tmp_path.unlink()
        raise


#: Errors of the storage under the output (not of the program): the user's to fix.
STORAGE_ERRNOS = frozenset({errno.ENOSPC, errno.EDQUOT, errno.EFBIG, errno.EROFS, errno.EIO})


def storage_error_message(target: str | os.PathLike[str], exc: OSError) -> str:
    """One line naming the output and the storage fault, with the way out.

    The fault is said in the error number's own words (``os.strerror``): a library's message
    (HDF5's holds its write buffer's address, over several lines) says no more than that.

    Examples
    --------
    >>> storage_error_message("out/model.json", OSError(errno.ENOSPC, "No space left on device"))
    "cannot write out/model.json: no space left on device (ENOSPC) on 'out'; free space there or write elsewhere (-o)"
    """
    code = exc.errno if exc.errno is not None else 0
    name = errno.errorcode.get(code, str(code))
    folder = Path(target).parent if str(Path(target).parent) else Path(".")
    what = os.strerror(code)[:1].lower() + os.strerror(code)[1:] if code else str(exc)
    fix = {errno.EROFS: "the file system is read-only: write elsewhere (-o)",
           errno.EDQUOT: "free space within your quota or write elsewhere (-o)",
           errno.EFBIG: "the file system cannot hold a file this large: write elsewhere (-o)",
           errno.EIO: "the device failed: check it or write elsewhere (-o)"}.get(
        code, "free space there or write elsewhere (-o)")
    return f"cannot write {target}: {what} ({name}) on '{folder}'; {fix}"


def write_text_atomic(target: str | os.PathLike[str], text: str) -> None:
    """Write ``text`` to ``target`` atomically (UTF-8)."""
    with atomic_path(target) as tmp:
        tmp.write_text(text, encoding="utf-8")


def write_json_atomic(target: str | os.PathLike[str], obj: Any) -> None:
    """Write ``obj`` as indented JSON to ``target`` atomically."""
    write_text_atomic(target, json.dumps(obj, indent=2, allow_nan=False) + "\n")
