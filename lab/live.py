"""The live window: voltage (command and monitor) and laser reading against time while a run goes on.

A run-engine subscriber. The engine keeps the main thread (it owns the signal handling that the
safety guarantee relies on), so the window pumps Qt's events from the subscriber at most every
50 ms of wall time instead of running its own loop. Plots use pyqtgraph with clipToView and
autoDownsample, so an hour of samples stays responsive; data are held in preallocated, growing
numpy buffers. People's units on the axes: kV, mm, s.
"""

from __future__ import annotations

import math
import time

import numpy as np


class LiveWindow:
    """Create after a QApplication exists (``LiveWindow.app()`` makes one)."""

    REFRESH = 0.05  # s of wall time between redraws

    @staticmethod
    def app():
        from PySide6 import QtWidgets

        return QtWidgets.QApplication.instance() or QtWidgets.QApplication([])

    def __init__(self, title: str = "lab run"):
        import pyqtgraph as pg

        self.app()
        pg.setConfigOptions(antialias=False)
        self.win = pg.GraphicsLayoutWidget(title=title)
        self.win.resize(900, 600)
        self.status = self.win.addLabel("starting", row=0, col=0)
        self.p_v = self.win.addPlot(row=1, col=0, title="voltage")
        self.p_v.setLabel("left", "kV")
        self.p_v.addLegend()
        self.p_d = self.win.addPlot(row=2, col=0, title="laser")
        self.p_d.setLabel("left", "mm")
        self.p_d.setLabel("bottom", "time", "s")
        self.p_d.setXLink(self.p_v)
        for p in (self.p_v, self.p_d):
            p.setClipToView(True)
            p.setDownsampling(auto=True, mode="peak")
            p.showGrid(x=True, y=True, alpha=0.3)
        self.c_cmd = self.p_v.plot(pen="y", name="command")
        self.c_mon = self.p_v.plot(pen="c", name="monitor")
        self.c_disp = self.p_d.plot(pen="w")
        self._n = 0
        self._buf = {k: np.empty(4096) for k in ("t", "cmd", "mon", "disp")}
        self._last = 0.0
        self.win.show()

    def _grow(self) -> None:
        for k, v in self._buf.items():
            self._buf[k] = np.concatenate([v, np.empty_like(v)])

    def on_sample(self, s: dict) -> None:
        if self._n == self._buf["t"].size:
            self._grow()
        i = self._n
        b = self._buf
        b["t"][i] = s["time"]
        b["cmd"][i] = s["voltage_command"] / 1e3
        b["mon"][i] = s["voltage_monitor"] / 1e3
        d = s["displacement"]
        b["disp"][i] = d * 1e3 if d is not None and math.isfinite(d) else np.nan
        self._n += 1
        now = time.monotonic()
        if now - self._last >= self.REFRESH:
            self.redraw()
            self._last = now

    def on_event(self, t: float, message: str) -> None:
        self.status.setText(f"{t:.2f} s: {message}")
        self.app().processEvents()

    def redraw(self) -> None:
        n, b = self._n, self._buf
        self.c_cmd.setData(b["t"][:n], b["cmd"][:n])
        if np.isfinite(b["mon"][:n]).any():
            self.c_mon.setData(b["t"][:n], b["mon"][:n])
        self.c_disp.setData(b["t"][:n], b["disp"][:n], connect="finite")
        self.app().processEvents()

    @property
    def samples(self) -> int:
        return self._n

    def close(self) -> None:
        """Close and delete the window now: widgets left to the interpreter's final garbage
        collection can outlive the QApplication and crash at exit (a PySide6 pitfall)."""
        self.redraw()
        self.win.close()
        self.win.deleteLater()
        self.app().processEvents()
        self.win = None
