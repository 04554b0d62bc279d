"""Job notices between processes and machines that share one PostgreSQL database (LISTEN /
NOTIFY), beside `notify`'s notices within one process and from its solver processes.

* `publish(session, job_id)`: a `pg_notify` in the session's own transaction — PostgreSQL
  delivers it when that transaction commits and drops it when it rolls back, so a notice never
  runs ahead of the row it announces. Nothing on other databases.
* `listen(url)`: a thread in this process holding one connection that LISTENs, re-announcing
  every notice here (`notify.announce`): a job enqueued by the workbench wakes a `robocal
  worker` on another machine at once, and a remote solver's progress reaches the workbench's
  event streams without waiting for their poll. Losing its connection, it reconnects every
  second; meanwhile the pollers' timers carry on (a notice is a hint, never the truth).
  One listener per process and database, however many callers ask (`listen` counts them).
"""

from __future__ import annotations

import logging
import threading
from collections.abc import Callable
from typing import Any

from sqlalchemy import func, select
from sqlalchemy.engine import make_url
from sqlalchemy.orm import Session

from . import notify

log = logging.getLogger("robocal.worker")

CHANNEL = "robocal_jobs"


def publish(session: Session, job_id: int, *, claimable: bool = False) -> None:
    """Announce job `job_id` to every listening process once `session` commits (PostgreSQL)."""
    if session.get_bind().dialect.name == "postgresql":
        session.execute(select(func.pg_notify(CHANNEL, notify.encode(job_id, claimable).decode("ascii"))))


def _conninfo(url: str) -> dict[str, Any]:
    """libpq keywords of a SQLAlchemy PostgreSQL URL (its query, e.g. application_name, too)."""
    parsed = make_url(url)
    args: dict[str, Any] = parsed.translate_connect_args(username="user", database="dbname")
    args.update({k: v for k, v in parsed.query.items() if isinstance(v, str)})
    return args


class _Listener:
    def __init__(self, url: str) -> None:
        self.url = url
        self.users = 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="robocal-pg-notices", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        import psycopg

        while not self._stop.is_set():
            try:
                with psycopg.connect(**_conninfo(self.url), autocommit=True) as conn:
                    conn.execute(f"LISTEN {CHANNEL}")
                    while not self._stop.is_set():
                        for notice in conn.notifies(timeout=1.0):
                            decoded = notify.decode(notice.payload.encode("ascii"))
                            if decoded is not None:
                                notify.announce(decoded[0], claimable=decoded[1])
            except Exception:  # the database went away: reconnect, pollers cover the gap
                log.warning("job notices from the database interrupted; reconnecting", exc_info=True)
                self._stop.wait(1.0)

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(timeout=3)


_listeners: dict[str, _Listener] = {}
_lock = threading.Lock()


def listen(url: str) -> Callable[[], None]:
    """Re-announce in this process the notices published on the database at `url` (PostgreSQL;
    elsewhere nothing). Returns the function that stops listening (the last caller's stops the
    thread)."""
    if not url.startswith("postgresql"):
        return lambda: None
    with _lock:
        listener = _listeners.get(url)
        if listener is None:
            listener = _listeners[url] = _Listener(url)
        listener.users += 1
    done = threading.Event()

    def stop() -> None:
        if done.is_set():
            return
        done.set()
        with _lock:
            listener.users -= 1
            last = listener.users == 0
            if last:
                del _listeners[url]
        if last:
            listener.stop()

    return stop


def listening(url: str) -> bool:
    """Whether this process listens for the notices of the database at `url`."""
    with _lock:
        return url in _listeners
