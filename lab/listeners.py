"""The run's listeners (the terminal, the live window): told of every sample and event after the file.

A listener that fails (a closed terminal, a gone pipe, a crashed window) is dropped with an event in
the file, never the run: a display is never a reason to lose a run or its ending. Used by both the
polled loop (lab.engine) and the clocked one (lab.acquisition).
"""

from __future__ import annotations

from typing import Callable, Protocol


class Subscriber(Protocol):
    def on_sample(self, sample: dict) -> None: ...
    def on_event(self, t: float, message: str) -> None: ...


class Listeners:
    """Calls each subscriber; one that raises is dropped, and the drop is recorded while the file is open."""

    def __init__(self, subscribers, recorder, now: Callable[[], float]):
        self._subs: list[Subscriber] = list(subscribers)
        self._recorder, self._now = recorder, now

    def listening(self) -> bool:
        return bool(self._subs)

    def __call__(self, call: Callable[[Subscriber], object]) -> None:
        for s in list(self._subs):
            try:
                call(s)
            except Exception as exc:  # noqa: BLE001 - a display is never a reason to lose a run
                self._subs.remove(s)
                if not self._recorder.closed:  # after the ending is on disk, nothing more is written
                    self._recorder.event(self._now(), f"subscriber {type(s).__name__} dropped: "
                                                      f"{type(exc).__name__}: {exc}")
