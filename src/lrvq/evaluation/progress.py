"""Progress bars that never go quiet: a long step (a batch of 64 scenes sampled 200 times, a
report pass) redraws its bar every few seconds even between updates, so its elapsed time keeps
moving and a user can see the command is working."""

from __future__ import annotations

import threading

from tqdm.auto import tqdm


class TickingBar(tqdm):
    """A tqdm bar (on stderr) redrawn every ``every`` seconds by a daemon thread until closed."""

    def __init__(self, *args, every: float = 5.0, **kwargs):
        super().__init__(*args, **kwargs)
        self._stop = threading.Event()
        self._ticker = None
        if not self.disable:
            self._ticker = threading.Thread(target=self._tick, args=(every,), daemon=True)
            self._ticker.start()

    def _tick(self, every: float) -> None:
        while not self._stop.wait(every):
            self.refresh()

    def close(self) -> None:
        stop = getattr(self, "_stop", None)
        if stop is not None:
            stop.set()
            if self._ticker is not None and self._ticker is not threading.current_thread():
                self._ticker.join()
        super().close()


def agent_bar(total: int, desc: str, enabled: bool, initial: int = 0, every: float = 5.0, **kwargs) -> tqdm:
    """A bar counting agents (a batch costs about its agents), redrawn every ``every`` s."""
    return TickingBar(total=total, initial=initial, desc=desc, unit="agent", disable=not enabled, leave=False,
                      every=every, **kwargs)
