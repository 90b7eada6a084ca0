"""API keys and the bind rule of dbfly-serve: loopback only unless a key is configured.

The key comes from an environment variable or a file, never from the command line (where it
would sit in the shell history and in every process listing); it is compared in constant time."""
from __future__ import annotations

import hmac
import ipaddress
import os
import socket
import stat
from pathlib import Path

MIN_KEY_CHARS = 16
AUTH_HEADER = "Authorization"  # "Bearer <key>"


class ServeConfigError(ValueError):
    """A serve setting that is refused (bind address without a key, a bad key file...)."""


def load_api_key(env_var: "str | None", key_file: "str | None") -> "tuple[str | None, str]":
    """(key or None, where it came from). A configured file must exist and hold a key; an empty
    environment variable counts as unset. Both configured is refused (which one wins would be a guess)."""
    from_env = os.environ.get(env_var, "").strip() if env_var else ""
    if key_file and from_env:
        raise ServeConfigError(f"an API key is set both in ${env_var} and in serve.api_key_file={key_file}: keep one")
    if key_file:
        p = Path(key_file)
        if not p.is_file():
            raise ServeConfigError(f"serve.api_key_file={key_file} is not a file")
        if p.stat().st_mode & (stat.S_IRWXG | stat.S_IRWXO):
            raise ServeConfigError(f"serve.api_key_file={key_file} is readable by others: chmod 600 it")
        key, where = p.read_text().strip(), f"file {key_file}"
    elif from_env:
        key, where = from_env, f"${env_var}"
    else:
        return None, "none"
    if len(key) < MIN_KEY_CHARS:
        raise ServeConfigError(f"the API key from {where} is shorter than {MIN_KEY_CHARS} characters")
    return key, where


def is_loopback(host: str) -> bool:
    """True when every address ``host`` resolves to is a loopback address."""
    try:
        infos = socket.getaddrinfo(host, None)
    except socket.gaierror as e:
        raise ServeConfigError(f"serve.host={host!r} does not resolve: {e}") from None
    return bool(infos) and all(ipaddress.ip_address(i[4][0].split("%")[0]).is_loopback for i in infos)


def check_bind(host: str, key: "str | None") -> None:
    """Refuse to listen beyond this machine without an API key."""
    if key is None and not is_loopback(host):
        raise ServeConfigError(f"serve.host={host} is reachable from other machines: set an API key "
                               f"(environment variable serve.api_key_env, or serve.api_key_file) or bind 127.0.0.1")


def key_matches(header_value: "str | None", key: str) -> bool:
    """Constant-time check of an ``Authorization: Bearer <key>`` header."""
    if not header_value or not header_value.startswith("Bearer "):
        return False
    return hmac.compare_digest(header_value[len("Bearer "):].strip().encode(), key.encode())
