"""The link's pre-shared key: read from a file only the user can read, never from the command line.

A key file holds at least :data:`MIN_KEY_CHARS` printable characters on one line (whitespace around
them is ignored), e.g. made with::

    (umask 077; python3 -c "import secrets; print(secrets.token_hex(32))" > ~/.drake-baxter.key)

Both programs take it as ``--key-file PATH``, or from the file named by the environment variable
:data:`KEY_FILE_ENV`. A file that group or others may read or write is refused, as ssh refuses an
unprotected private key; so is anything that is not a regular file, or larger than
:data:`MAX_KEY_FILE_BYTES`. See ``docs/protocol.md`` for what the key protects.
"""

from __future__ import annotations

import os
import stat

from drake_baxter.errors import ConfigurationError

__all__ = ["KEY_FILE_ENV", "MAX_KEY_FILE_BYTES", "MIN_KEY_CHARS", "key_from_arguments", "load_key"]

#: The environment variable naming the key file (the key itself is never passed in the environment).
KEY_FILE_ENV = "DRAKE_BAXTER_KEY_FILE"
#: 32 hex digits are 128 bits: shorter keys are refused [characters].
MIN_KEY_CHARS = 32
#: A key file is one line; anything larger is not a key file [bytes].
MAX_KEY_FILE_BYTES = 4096


def load_key(path, what: str = "--key-file") -> bytes:
    """The key bytes in the file ``path``; ConfigurationError naming ``what`` and the path for a
    missing, non-regular, unprotected (group/other permissions, as ssh refuses), too large, too
    short or non-text file."""
    path = os.fspath(path)
    try:
        # O_NONBLOCK: a FIFO must not hang the open; it is refused as not a regular file just after.
        fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK)
    except FileNotFoundError:
        raise ConfigurationError(f"{what} {path}: no such file") from None
    except OSError as error:
        raise ConfigurationError(f"{what} {path}: cannot open: {error.strerror}") from None
    try:
        info = os.fstat(fd)
        if not stat.S_ISREG(info.st_mode):
            raise ConfigurationError(f"{what} {path}: not a regular file")
        if info.st_mode & 0o077:
            raise ConfigurationError(
                f"{what} {path}: permissions {stat.S_IMODE(info.st_mode):04o} are too open (group or others may "
                f"read it; anyone who reads the key can drive the robot): run chmod 600 {path}"
            )
        if info.st_size > MAX_KEY_FILE_BYTES:
            raise ConfigurationError(
                f"{what} {path}: {info.st_size} bytes is not a key file (at most {MAX_KEY_FILE_BYTES})"
            )
        data = os.read(fd, MAX_KEY_FILE_BYTES + 1)
    finally:
        os.close(fd)
    try:
        text = data.decode("ascii").strip()
    except UnicodeDecodeError:
        raise ConfigurationError(f"{what} {path}: a key file holds printable ASCII text (e.g. 64 hex digits)") from None
    if "\n" in text or not text.isprintable():
        raise ConfigurationError(f"{what} {path}: a key file holds one line of printable text")
    if len(text) < MIN_KEY_CHARS:
        raise ConfigurationError(
            f"{what} {path}: the key has {len(text)} characters, at least {MIN_KEY_CHARS} are "
            'needed (e.g. python3 -c "import secrets; print(secrets.token_hex(32))")'
        )
    return text.encode("ascii")


def key_from_arguments(key_file: str | None, environ=None) -> bytes:
    """The key of ``--key-file``, else of the file named by $DRAKE_BAXTER_KEY_FILE, else b"" (no key)."""
    environ = os.environ if environ is None else environ
    if key_file is not None:
        return load_key(key_file, "--key-file")
    named = environ.get(KEY_FILE_ENV)
    if named:
        return load_key(named, f"${KEY_FILE_ENV}")
    return b""
