"""The MLflow client of a tracking URI, and the store URIs (a local SQLite database by default).

SQLite locking: MLflow sets ``busy_timeout`` to 20 s, but concurrent writers can still get
``database is locked`` (lock upgrade deadlocks fail at once). Every client call here is
retried with jittered exponential backoff on that error (:data:`LOCK_RETRIES` attempts);
other errors propagate unchanged. Opening a fresh database creates its schema (alembic
migrations), which fails and corrupts it when processes race; the first open in each
process therefore holds an exclusive ``flock`` on ``<db>.lock`` (POSIX only).
"""
from __future__ import annotations

import functools
import logging
import os
import random
import re
import time
from pathlib import Path

LOCK_RETRIES = 10
_log = logging.getLogger("dbfly.tracking.mlflow_log")


# ------------------------------------------------------------------------- client
def is_locked(e: BaseException) -> bool:
    msg = str(e).lower()
    return "database is locked" in msg or "database table is locked" in msg


def retry(fn, *args, **kw):
    """``fn(*args, **kw)``, retried with backoff while SQLite says the database is locked."""
    for attempt in range(LOCK_RETRIES):
        try:
            return fn(*args, **kw)
        except Exception as e:  # noqa: BLE001 - only lock errors are retried
            if attempt == LOCK_RETRIES - 1 or not is_locked(e):
                raise
            _log.info("%s: database locked, retry %d/%d", getattr(fn, "__name__", fn), attempt + 1, LOCK_RETRIES)
            time.sleep(min(0.05 * 2 ** attempt, 3.0) * (0.5 + random.random()))


@functools.cache
def open_store(uri: str):
    """One ``MlflowClient`` per URI and process. A fresh SQLite database gets its schema on
    first open (alembic), which corrupts it when processes race: opened under ``flock(<db>.lock)``."""
    from mlflow import MlflowClient

    db = sqlite_db(uri)
    if db is None or os.name != "posix":
        return retry(MlflowClient, uri)
    import fcntl

    db.parent.mkdir(parents=True, exist_ok=True)
    with open(f"{db}.lock", "a") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)  # released when the file closes
        return retry(MlflowClient, uri)


class Client:
    """The process's ``MlflowClient`` for ``uri``, every method call going through :func:`retry`."""

    def __init__(self, uri: str):
        self.raw = open_store(uri)

    def __getattr__(self, name):
        attr = getattr(self.raw, name)
        return functools.partial(retry, attr) if callable(attr) else attr


# ------------------------------------------------------------------------- URIs
def tracking_uri(cfg_uri: str | None, log_dir) -> str:
    """``cfg_uri`` unchanged if set (e.g. ``http://host:5000``), else ``sqlite:///<abs log_dir>/mlflow.db``
    (``log_dir`` is created)."""
    if cfg_uri:
        return str(cfg_uri)
    d = Path(log_dir).expanduser().resolve()
    d.mkdir(parents=True, exist_ok=True)
    return f"sqlite:///{d / 'mlflow.db'}"


def artifact_root(log_dir) -> str:
    """File URI of ``<abs log_dir>/mlartifacts``, the artifact root beside a SQLite store."""
    return (Path(log_dir).expanduser().resolve() / "mlartifacts").as_uri()


def sqlite_db(uri: str) -> Path | None:
    """The database file of a ``sqlite:`` URI (None for other stores and in-memory DBs)."""
    if not uri.startswith("sqlite:"):
        return None
    from sqlalchemy.engine import make_url

    db = make_url(uri).database
    return Path(db).resolve() if db and db != ":memory:" else None


def safe_name(name: str) -> str:
    return re.sub(r"[^A-Za-z0-9._-]+", "_", name).strip("._") or "experiment"
