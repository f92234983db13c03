"""Progress bars for long runs, shown only where a person watches them.

Every long loop of the package reports through :func:`progress` (wrap an iterable) or
:func:`progress_bar` (count by hand). ``enabled`` decides whether a bar appears:

- ``None`` (the default): only when stderr is a terminal, so logs, pipes and CI output stay free
  of bars;
- ``True``: always (the verbs' ``--progress``); outside a terminal the bar is redrawn at most
  every :data:`LOG_INTERVAL_S` seconds so a log gets a few lines, not hundreds;
- ``False``: never (the verbs' ``--quiet``).
"""

from __future__ import annotations

import sys
from collections.abc import Iterable, Iterator
from typing import Any, Protocol, TypeVar

T = TypeVar("T")

# smallest interval between two redraws of a bar that does not go to a terminal [s]
LOG_INTERVAL_S = 30.0


class Bar(Protocol):
    """What a progress bar offers: count ``n`` more done items, and finish."""

    def update(self, n: int = 1) -> Any: ...

    def close(self) -> None: ...


class _NoBar:
    """A bar that shows nothing."""

    def update(self, n: int = 1) -> None:
        return None

    def close(self) -> None:
        return None

    def __enter__(self) -> _NoBar:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def shown(enabled: bool | None) -> bool:
    """Whether a bar appears: ``enabled`` if given, else whether stderr is a terminal."""
    if enabled is not None:
        return bool(enabled)
    try:
        return sys.stderr.isatty()
    except (AttributeError, ValueError):   # replaced or closed stderr
        return False


def progress_bar(total: int | None, desc: str, unit: str = "it",
                 enabled: bool | None = None) -> Bar:
    """A bar over ``total`` items labelled ``desc`` (a no-op bar when not :func:`shown`);
    call ``update(n)`` as items finish and ``close()`` (or use it as a context manager)."""
    if not shown(enabled):
        return _NoBar()
    from tqdm import tqdm

    terminal = shown(None)
    return tqdm(total=total, desc=desc, unit=unit, file=sys.stderr, dynamic_ncols=terminal,
                mininterval=0.5 if terminal else LOG_INTERVAL_S,
                maxinterval=10.0 if terminal else LOG_INTERVAL_S)


def progress(iterable: Iterable[T], *, total: int | None = None, desc: str, unit: str = "it",
             enabled: bool | None = None) -> Iterable[T]:
    """``iterable`` itself when no bar is :func:`shown`, else its items with a bar labelled
    ``desc`` over ``total`` (default ``len(iterable)``). An item counts as done when it is
    handed out, so a loop that breaks at its last item still ends at total/total; the bar
    closes when the iteration ends or the loop is left."""
    if not shown(enabled):
        return iterable
    if total is None and hasattr(iterable, "__len__"):
        total = len(iterable)  # type: ignore[arg-type]
    return _counted(iterable, progress_bar(total, desc, unit, True))


def _counted(iterable: Iterable[T], bar: Bar) -> Iterator[T]:
    try:
        for item in iterable:
            bar.update(1)
            yield item
    finally:
        bar.close()
