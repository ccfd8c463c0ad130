"""``mouse``: an interactive Tk window onto the control space (seed 000's interface).

The window shows the embedding: every training pose as a dot coloured by its motion label,
thin lines between consecutive frames, each label's name at the medoid of its points (the
annotated regions of seed 000's Fig. 7a); the cursor; the robot's current pose projected back
into the space (``embedder.to_control`` of its fingertips, when the robot has fingertip IK);
and a status line (task, grasp phase, contacts, loop rate).

Moving the mouse over the canvas drives the hand continuously (an event per poll while the
pointer moves); a left click sets a target (a ``click`` event, seed 000's mode); the space bar
freezes/unfreezes the cursor; ``r`` puts the cursor back on its start point, unfreezes, and asks
the planner to start the current trial over (a ``reset`` event).

Tk comes with Python; it needs an X display (``$DISPLAY``). Polling processes the window's
pending events and never blocks, so the loop's pacing (``realtime: true``) sets the rate.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from typing import Any, Literal

import numpy as np
from pydantic import Field

from sparsectl.errors import UserError
from sparsectl.plugin import PluginConfig, Tick
from sparsectl.plugins.inputs.cursor.base import CursorDevice
from sparsectl.types import Event, FloatArray

__all__ = ["MouseWindow", "CanvasMap"]


class CanvasMap:
    """Control coordinates <-> canvas pixels: the embedding's box with a margin, equal scale,
    y pointing up."""

    def __init__(self, points: FloatArray, width: int, height: int, margin: float = 0.08):
        P = np.asarray(points, float)
        lo, hi = P.min(axis=0), P.max(axis=0)
        span = np.maximum(hi - lo, 1e-9)
        self.lo = lo - margin * span
        span = span * (1 + 2 * margin)
        self.scale = float(min(width / span[0], height / span[1]))
        self.width, self.height = width, height
        # centre the box on the canvas
        self.off = np.array(
            [(width - self.scale * span[0]) / 2, (height - self.scale * span[1]) / 2]
        )

    def to_canvas(self, z: FloatArray) -> FloatArray:
        Z = np.atleast_2d(np.asarray(z, float))
        x = self.off[0] + (Z[:, 0] - self.lo[0]) * self.scale
        y = self.height - (self.off[1] + (Z[:, 1] - self.lo[1]) * self.scale)
        out = np.c_[x, y]
        return out[0] if np.asarray(z).ndim == 1 else out

    def to_control(self, px: float, py: float) -> FloatArray:
        x = (px - self.off[0]) / self.scale + self.lo[0]
        y = (self.height - py - self.off[1]) / self.scale + self.lo[1]
        return np.array([x, y])


def _hex(rgb: Sequence[int]) -> str:
    r, g, b = (int(c) for c in rgb)
    return f"#{r:02x}{g:02x}{b:02x}"


class MouseWindow(CursorDevice["MouseWindow.Config"]):
    """A Tk window: move the mouse in the embedding to drive the hand, click to set a target."""

    class Config(PluginConfig):
        type: Literal["mouse"] = "mouse"
        width: int = Field(720, ge=200, le=4000, description="Canvas width (px).")
        height: int = Field(560, ge=200, le=4000, description="Canvas height (px).")
        title: str = Field("sparsectl: sparse control", description="Window title.")
        point_radius: int = Field(3, ge=1, le=20, description="Radius of a training dot (px).")
        status_every: int = Field(
            6, ge=1, le=1000, description="Redraw the robot marker and status every N ticks."
        )

    def open(self) -> MouseWindow:
        super().open()
        try:
            import tkinter as tk
        except ImportError as exc:  # pragma: no cover - Python without Tk
            raise UserError(f"mouse: tkinter is not available ({exc})") from exc
        cfg = self.config
        emb = self.context.get("embedder")
        E = getattr(emb, "embedding_", None)
        if E is None:
            raise UserError("mouse: needs a fitted embedder in the config (its embedding is shown)")
        self.E = np.asarray(E, float)
        try:
            root = tk.Tk()
        except tk.TclError as exc:
            raise UserError(f"mouse: cannot open a window ({exc}); is $DISPLAY set?") from exc
        self._tk = tk
        self._root: Any = root
        root.title(cfg.title)
        canvas = tk.Canvas(
            root,
            width=cfg.width,
            height=cfg.height,
            background="white",
            highlightthickness=0,
            borderwidth=0,
        )
        canvas.pack(fill="both", expand=True)
        self._status_var = tk.StringVar(root, "")
        tk.Label(root, textvariable=self._status_var, anchor="w", font=("TkFixedFont", 10)).pack(
            fill="x"
        )
        self.canvas = canvas
        self.map = CanvasMap(self.E, cfg.width, cfg.height)
        self._draw_embedding()
        from sparsectl.plugins.grasp.subspace.tasks import medoid

        sub = self.E[:: max(1, len(self.E) // 400)]
        self.start = sub[medoid(sub)].copy()
        self.z = self.start.copy()
        self.frozen = False
        self._moved = False
        self._pending_click = False
        self._resets = 0
        self._pending_reset = False
        self._cursor_item = canvas.create_oval(0, 0, 0, 0, outline="red", width=2)
        self._target_item = canvas.create_oval(0, 0, 0, 0, outline="#ffb000", width=3)
        self._robot_item = canvas.create_rectangle(0, 0, 0, 0, outline="#0090ff", width=2)
        self._place(self._cursor_item, self.z, 7)
        canvas.bind("<Motion>", self._on_motion)
        canvas.bind("<Button-1>", self._on_click)
        root.bind("<space>", self._on_space)
        root.bind("<KeyPress-r>", self._on_reset)
        self._wall = time.perf_counter()
        self._ticks = 0
        self._rate = 0.0
        root.update()
        return self

    # ------------------------------------------------------------------ drawing

    def _draw_embedding(self) -> None:
        from sparsectl.plugins.grasp.subspace.tasks import medoid
        from sparsectl.recording import label_colour

        c = self.canvas
        px = self.map.to_canvas(self.E)
        c.create_line(*px.reshape(-1).tolist(), fill="#d0d0d0", width=1)
        data = self.context.get("data")
        labels = None
        if data is not None:
            lab = np.asarray(data.labels).astype(str)[np.asarray(data.mask, bool)]
            if len(lab) == len(self.E):
                labels = lab
        r = self.config.point_radius
        if labels is None:
            for x, y in px:
                c.create_oval(x - r, y - r, x + r, y + r, fill="#606060", outline="")
            return
        names = sorted(set(labels.tolist()))
        for k, name in enumerate(names):
            colour = _hex(label_colour(k, len(names)))
            sel = labels == name
            for x, y in px[sel]:
                c.create_oval(x - r, y - r, x + r, y + r, fill=colour, outline="")
            pts = px[sel]
            if len(pts):
                mx, my = pts[medoid(pts[:: max(1, len(pts) // 200)])]
                c.create_text(mx, my - 10, text=name or "?", fill=colour, font=("TkDefaultFont", 9))

    def _place(self, item: int, z: FloatArray, r: float) -> None:
        x, y = self.map.to_canvas(z)
        self.canvas.coords(item, x - r, y - r, x + r, y + r)

    # ------------------------------------------------------------------ events

    def _on_motion(self, ev: Any) -> None:
        if self.frozen:
            return
        self.z = self.map.to_control(float(ev.x), float(ev.y))
        self._moved = True

    def _on_click(self, ev: Any) -> None:
        if not self.frozen:
            self.z = self.map.to_control(float(ev.x), float(ev.y))
        self._pending_click = True
        self._moved = True
        self._place(self._target_item, self.z, 10)

    def _on_space(self, _ev: Any) -> None:
        self.frozen = not self.frozen

    def _on_reset(self, _ev: Any) -> None:
        self.frozen = False
        self.z = self.start.copy()
        self._moved = True
        self._pending_reset = True
        self._resets += 1

    def poll(self, t: float) -> Sequence[Event]:
        root = self.__dict__.get("_root")
        if root is None:
            return []
        try:
            root.update()
        except self._tk.TclError:  # the window was closed: no more input
            self._root = None
            return []
        if not (self._moved or self._pending_click):
            return []
        click, self._pending_click = self._pending_click, False
        reset, self._pending_reset = self._pending_reset, False
        self._moved = False
        self._place(self._cursor_item, self.z, 7)
        return [self._emit(t, self.z, click, reset)]

    def feedback(self, tick: Tick) -> None:
        self._ticks += 1
        if self.__dict__.get("_root") is None or self._ticks % self.config.status_every:
            return
        now = time.perf_counter()
        self._rate = self.config.status_every / max(now - self._wall, 1e-9)
        self._wall = now
        status = tick.info.get("grasp") or {}
        parts = [f"t {tick.t:6.2f} s", f"{self._rate:5.1f} Hz"]
        if status.get("task"):
            parts.append(f"task {status['task']} ({status.get('phase')})")
            goal = (
                status.get("preshape") if status.get("phase") in ("transit", "approach") else None
            )
            parts.append(f"aim: {goal or status.get('target')}")
        if tick.state is not None and tick.state.contacts:
            touching = [k for k, v in tick.state.contacts.items() if v]
            parts.append("contacts: " + (", ".join(touching) or "none"))
        if self.frozen:
            parts.append("FROZEN (space)")
        self._status_var.set("  |  ".join(parts))
        self._draw_robot(tick)

    def _draw_robot(self, tick: Tick) -> None:
        robot = self.context.get("robot")
        emb = self.context.get("embedder")
        ik = getattr(robot, "ik", None)
        if ik is None or tick.state is None or emb is None:
            return
        try:
            tips = ik.forward(np.asarray(tick.state.q, float)) / 1.5
            zr = emb.to_control(tips.reshape(-1))
        except (ValueError, AttributeError):
            return
        self._place(self._robot_item, zr, 6)

    @property
    def window_title(self) -> str:
        return self.config.title

    def close(self) -> None:
        root = self.__dict__.pop("_root", None)
        if root is not None:
            try:
                root.destroy()
            except Exception:  # noqa: BLE001 - a window that is already gone
                pass

    def metrics(self) -> dict[str, Any]:
        out = super().metrics()
        if "_resets" in self.__dict__:
            out.update(resets=self._resets, frozen=bool(self.frozen))
        return out
