"""Typed progress events out of the solver, a cancellation token into it."""
from __future__ import annotations

import threading
from dataclasses import dataclass


class Cancelled(Exception):
    """Raised inside the solver when its CancelToken was set."""


@dataclass(frozen=True)
class Event:
    kind: str  # STATUS (a stage starts), PROGRESS, WARN, DONE
    stage: str  # export, detector, direct, link, refine, solve, gather ...
    fraction: float = 0.0  # progress of the whole run in [0, 1]
    message: str = ""


class CancelToken:
    """Set from any thread; the solver checks it between batches (~0.1 s apart)."""

    def __init__(self):
        self._flag = threading.Event()

    def cancel(self):
        self._flag.set()

    @property
    def cancelled(self) -> bool:
        return self._flag.is_set()


class Reporter:
    """Sends events to one callback and raises Cancelled when asked to stop."""

    def __init__(self, on_event=None, cancel: CancelToken | None = None):
        self.on_event = on_event
        self.cancel = cancel
        self.warnings: list[str] = []
        self.fraction = 0.0

    def check(self):
        if self.cancel is not None and self.cancel.cancelled:
            raise Cancelled("bake cancelled")

    def emit(self, kind, stage, message="", fraction=None):
        if fraction is not None:  # progress never runs backwards
            self.fraction = max(self.fraction, min(1.0, float(fraction)))
        if kind == "WARN":
            self.warnings.append(message)
        if self.on_event is not None:
            self.on_event(Event(kind, stage, self.fraction, message))
        self.check()

    def status(self, stage, message="", fraction=None):
        self.emit("STATUS", stage, message, fraction)

    def progress(self, stage, fraction, message=""):
        self.emit("PROGRESS", stage, message, fraction)

    def warn(self, stage, message):
        self.emit("WARN", stage, message)
