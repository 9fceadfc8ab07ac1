"""Atomic file and folder writes: a temporary name beside the target, then a rename.

Every stage writes through these, so an interrupted run never leaves a partial
checkpoint, shard or bag under its final name.
"""

from __future__ import annotations

import errno
import hashlib
import os
import shutil
import tempfile
from pathlib import Path
from typing import Callable, NoReturn

from vidpred_ros.errors import InputError

#: Free bytes under which a failed write is put down to a full file system: NumPy's and safetensors'
#: short writes say only how much was written, not why.
NEARLY_FULL_BYTES = 64 << 20
_CAUSES = {errno.ENOSPC: "no space left on the device", errno.EDQUOT: "the disk quota is exceeded",
           errno.EACCES: "permission denied", errno.EPERM: "permission denied",
           errno.EROFS: "the file system is read-only"}


def write_failure(path: Path, error: BaseException) -> InputError | None:
    """A one-line InputError naming ``path`` and the cause of a failed write (a full disk, no permission, a
    read-only file system), or None where ``error`` is something else (a missing program, a bug, bad
    input), which then keeps its own message."""
    code = getattr(error, "errno", None)
    cause = _CAUSES.get(code or 0)
    if cause is None and "No space left on device" in str(error):
        cause = _CAUSES[errno.ENOSPC]
    free = _free_bytes(Path(path))
    if cause is None and isinstance(error, OSError) and code is None and free is not None \
            and free < NEARLY_FULL_BYTES:
        cause = _CAUSES[errno.ENOSPC]  # a short write (no errno) on a nearly full file system
    if cause is None:
        return None
    where = f"; {free / 2**20:.1f} MiB free there" if free is not None else ""
    return InputError(f"{path}: cannot be written: {cause}{where}")


def raise_write_failure(path: Path, error: OSError) -> NoReturn:
    """``write_failure``'s error for ``error``, or ``error`` itself where it is no failed write."""
    failure = write_failure(path, error)
    if failure is None:
        raise error
    raise failure from error


def _free_bytes(path: Path) -> int | None:
    for folder in (path, *path.parents):
        if folder.exists():
            try:
                return shutil.disk_usage(folder).free
            except OSError:
                return None
    return None


def atomic_write(path: Path, write: Callable[[Path], None]) -> None:
    """Call ``write(tmp_path)`` on a temporary file beside ``path``, then rename it into place. A write that
    fails for want of space or permission is an InputError naming ``path`` and the cause."""
    path = Path(path)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        # The temporary name keeps the suffix, for writers that choose a format by it.
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=f".tmp{path.suffix}", dir=path.parent)
    except OSError as error:
        raise_write_failure(path, error)
    os.close(fd)
    try:
        write(Path(tmp))
        os.chmod(tmp, 0o644)  # mkstemp makes 0600; a result is for everyone to read
        os.replace(tmp, path)
    except BaseException as error:
        Path(tmp).unlink(missing_ok=True)
        failure = write_failure(path, error) if isinstance(error, Exception) else None
        if failure is not None:
            raise failure from error
        raise


def atomic_write_text(path: Path, text: str) -> None:
    atomic_write(path, lambda tmp: tmp.write_text(text))


def atomic_directory(path: Path, fill: Callable[[Path], None]) -> None:
    """Fill a staging folder beside ``path``, then rename it to ``path``, replacing an older one."""
    path = Path(path)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        staging = Path(tempfile.mkdtemp(prefix=f".{path.name}.", suffix=".partial", dir=path.parent))
    except OSError as error:
        raise_write_failure(path, error)
    try:
        fill(staging)
        os.chmod(staging, 0o755)  # mkdtemp makes 0700
        if path.exists():
            stale = Path(tempfile.mkdtemp(prefix=f".{path.name}.", suffix=".stale", dir=path.parent))
            os.rename(path, stale / path.name)
            os.rename(staging, path)
            shutil.rmtree(stale, ignore_errors=True)
        else:
            os.rename(staging, path)
    except BaseException as error:
        shutil.rmtree(staging, ignore_errors=True)
        failure = write_failure(path, error) if isinstance(error, Exception) else None
        if failure is not None:
            raise failure from error
        raise


def remove_staging(folder: Path) -> list[Path]:
    """Remove the staging and stale folders and temporary files that killed writers left in ``folder``."""
    left = [p for p in Path(folder).glob(".*") if p.name.endswith((".partial", ".stale")) or ".tmp" in p.name]
    for path in left:
        shutil.rmtree(path, ignore_errors=True) if path.is_dir() else path.unlink(missing_ok=True)
    return left


def sha256_file(path: Path, chunk: int = 1 << 20) -> str:
    digest = hashlib.sha256()
    with open(path, "rb") as handle:
        while block := handle.read(chunk):
            digest.update(block)
    return digest.hexdigest()
