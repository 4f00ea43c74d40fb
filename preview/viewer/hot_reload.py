"""Hot reload for the viewer: the lookdev loop of `preview watch`, drawn instead of written.

The scene file and every file it names are watched (`preview.watch.SceneWatcher`), and each
save, or each edit made in the panel (`edits`: the scene's text with the edit in it, not yet
saved), goes through the same `preview.watch.LookdevSession.reload`: the one change rule
(re-render, re-shade the edited objects, or rebake). It runs on a worker thread, so the window
keeps drawing (and orbiting) the last good state while a bake runs; `poll`, on the GL thread,
hands a finished reload to the `Renderer` (`Renderer.load`). A scene that does not load keeps
the last good state on screen and leaves its one-line error in `status` until the next good
save. The same object serves the window and the offscreen (EGL) tests: nothing here needs a
window.

Updates queue as saves do in `watch`: the newest request wins (a slider dragged through ten
values reloads at most twice: the one running, then the last), and none is lost.
"""

from __future__ import annotations

import threading
import time
from pathlib import Path

from preview.watch import Change, LookdevSession, SceneWatcher


class HotReload:
    """A `LookdevSession` run off the GL thread, fed by file saves and panel edits."""

    def __init__(self, session: LookdevSession, watcher: SceneWatcher | None = None):
        """watcher: armed on the scene's files (made before the initial bake, so a save
        during it is not lost), or None: panel edits and `reload_file` only."""
        self.session = session
        self.text = self.file_text()  # what the panel edits: the file, or its unsaved edit
        self.status = ""  # the last reload's one line ("" when it went well)
        self.busy = threading.Event()  # a reload is running (side-by-side waits for it)
        self.loads = 0  # reloads applied so far (what depends on the scene restarts on one)
        self._lock = threading.Condition()
        self._request = None  # ("file",) or ("text", text): the next reload to run
        self._done = []  # finished (Change, scene, brickmap) for `poll`
        self._closed = False
        self.watcher = watcher
        threading.Thread(target=self._work, daemon=True, name="hot-reload").start()
        if self.watcher is not None:
            threading.Thread(target=self._relay, daemon=True, name="hot-reload-watch").start()

    def file_text(self):
        """The scene file as it is on disk now (None: unreadable)."""
        try:
            return Path(self.session.scene_path).read_text(encoding="utf-8")
        except (OSError, UnicodeDecodeError):
            return None

    # Requests ----------------------------------------------------------------------------
    def _ask(self, request):
        with self._lock:
            self._request = request
            self._lock.notify_all()

    def reload_file(self):
        """Reload the scene file (what a save does)."""
        self._ask(("file",))

    def edit(self, text):
        """Apply `text` (the scene with a panel edit, unsaved) by the same rule as a save."""
        self.text = text
        self._ask(("text", text))

    def _relay(self):
        while not self._closed:
            if self.watcher.saved(timeout=0.2):
                self.reload_file()

    def _work(self):
        while True:
            with self._lock:
                while self._request is None and not self._closed:
                    self._lock.wait(0.5)
                if self._closed:
                    return
                request, self._request = self._request, None
                self.busy.set()
            try:
                change = self.session.reload(request[1] if request[0] == "text" else None)
                if request[0] == "file" and change.error is None:
                    self.text = self.file_text()  # the saved file is what the panel edits now
                    self.watcher and self.watcher.follow()
                s = self.session
                result = (change, s.scene, s.bake.brickmap if s.bake else None)
            except Exception as e:  # shown in the window, not lost in a thread
                result = (Change("error", [], 0.0, f"reload failed: {e}"), None, None)
            with self._lock:
                self._done.append(result)
                self.busy.clear()
                self._lock.notify_all()

    # The GL thread -----------------------------------------------------------------------
    def poll(self, renderer) -> Change | None:
        """Hand the reloads finished since the last call to `renderer` (the GL thread's
        part: uploads); returns the last one's Change (None: nothing new)."""
        with self._lock:
            done, self._done = self._done, []
        last = None
        for change, scene, brickmap in done:
            last = change
            if change.error is not None:
                self.status = f"error: {change.error} (showing the last good scene)"
                continue
            renderer.load(scene, brickmap, brickmap_changed=change.change != "render")
            renderer.probe = renderer.comparison = None  # made for the old scene
            self.status = _describe(change)
            self.loads += 1
        return last

    def wait(self, timeout=120.0) -> bool:
        """Block until no reload is asked for or running (tests, scripted windows)."""
        deadline = time.monotonic() + timeout
        with self._lock:
            while self._request is not None or self.busy.is_set():
                left = deadline - time.monotonic()
                if left <= 0:
                    return False
                self._lock.wait(left)
        return True

    def close(self):
        self._closed = True
        with self._lock:
            self._lock.notify_all()
        if self.watcher is not None:
            self.watcher.stop()


def _describe(change: Change) -> str:
    what = {"render": "re-rendered (nothing baked changed)",
            "material": f"re-shaded {', '.join(change.rebaked or [])}",
            "rebake": "rebaked", "initial": "baked"}[change.change]
    return f"reloaded: {what} in {change.seconds_bake:.2f} s"
