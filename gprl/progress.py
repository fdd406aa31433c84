"""Progress bars on long work: shown when a person watches, silenced by ``progress=False``.

Every long phase (collecting data, fitting a world model, searching, evaluating) takes
``progress: bool | None``. ``None``, the default, means "when a person watches": stderr is a
terminal, or the code runs in a Jupyter kernel (where tqdm draws a notebook widget). Logs,
pipes, CI and tests get no bars unless asked for with ``progress=True``.
"""

from __future__ import annotations

import sys
from typing import Any

__all__ = ["ProgressBar", "show_progress"]


def show_progress(progress: bool | None) -> bool:
    """Resolve a ``progress`` argument: ``None`` is on in a terminal or a notebook, else off."""
    if progress is not None:
        return bool(progress)
    return _in_notebook() or bool(getattr(sys.stderr, "isatty", lambda: False)())


def _in_notebook() -> bool:
    shell = getattr(sys.modules.get("IPython"), "get_ipython", lambda: None)()
    return type(shell).__name__ == "ZMQInteractiveShell"


class ProgressBar:
    """A tqdm bar when enabled, else a stand-in with the same ``update``/``set_postfix``/``close``."""

    def __init__(self, progress: bool | None, *, total: int | None, description: str, unit: str,
                 initial: int = 0) -> None:
        self.bar: Any = None
        if show_progress(progress):
            from tqdm.auto import tqdm

            self.bar = tqdm(total=total, initial=initial, desc=description, unit=unit, dynamic_ncols=True)

    def __enter__(self) -> ProgressBar:
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.close()

    def update(self, n: int = 1) -> None:
        if self.bar is not None:
            self.bar.update(n)

    def set_postfix(self, **values: Any) -> None:
        if self.bar is not None:
            self.bar.set_postfix(**values)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()
            self.bar = None
