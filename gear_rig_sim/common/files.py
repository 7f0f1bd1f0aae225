"""Writing result files so that a reader never sees half of one: the one atomic-write helper."""
from __future__ import annotations

import os
import tempfile
from pathlib import Path
from typing import Callable


def atomic_write(path, write: Callable[[str], None]) -> None:
    """
    Call ``write(tmp_path)`` on a temporary file beside ``path``, then rename it over ``path``.

    The file gets the permissions a plain ``open(path, 'w')`` would (0666 less the umask), not
    mkstemp's 0600. On any failure the temporary file is removed and ``path`` is untouched.
    """
    path = Path(path)
    parent = path.parent if str(path.parent) else Path('.')
    fd, tmp = tempfile.mkstemp(dir=parent, prefix=f'.{path.name}.', suffix='.tmp')
    os.close(fd)
    try:
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)
        write(tmp)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def atomic_write_text(path, text: str) -> None:
    """``text`` into ``path`` atomically."""
    def write(tmp):
        with open(tmp, 'w') as fh:
            fh.write(text)
    atomic_write(path, write)


def check_writable(directory) -> None:
    """
    Raise OSError unless a file can be created in ``directory``.

    Tried, not guessed: root passes every permission check, and a read-only mount or a full disk
    shows only on a write.
    """
    directory = Path(directory) if str(directory) else Path('.')
    fd, tmp = tempfile.mkstemp(dir=directory, prefix='.write-check-')
    os.close(fd)
    os.unlink(tmp)


def os_error_text(exc: OSError) -> str:
    """Return an OSError as a short reason (``No space left on device``), without the traceback."""
    return exc.strerror or str(exc)
