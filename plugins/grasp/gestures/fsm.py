"""Seed 004's mode state machine (its Fig. 9): recognition, indicative, mapping and hold.

- recognition: G1 -> indicative, G2 -> mapping; other gestures keep the state.
- indicative: the index finger points at the table (Eqs. 5-7). Holding the pointed spot still
  (within ``dwell_radius`` for ``dwell_s``) confirms it: first the object, then the target; the
  pair is handed to whoever listens (:attr:`ModeFSM.on_selection`, the pick-and-place planner)
  and the machine returns to recognition (a new indication needs G1 released and shown again).
  A pause in pointing (another gesture) restarts the
  dwell; G2 -> mapping; G3 cancels the indication (-> recognition).
- mapping: the hand drives the end effector; G3 -> recognition.
- G4 (open hand) opens the gripper in any state except hold (an action when it is shown, not a
  state change).
- no hand (G21, or a stream timeout) -> hold from any state: the robot keeps its pose. When the
  hand is back, the machine returns to the state it held in (a mapping re-anchors the hand, so
  the arm does not jump by the distance the hand moved while unseen).

Every change is a :class:`Transition`, kept in :attr:`ModeFSM.transitions`.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Literal

import numpy as np
from numpy.typing import NDArray

__all__ = ["State", "ModeFSM", "Selection", "Transition", "STATES"]

State = Literal["recognition", "indicative", "mapping", "hold"]
STATES: tuple[State, ...] = ("recognition", "indicative", "mapping", "hold")

NO_HAND = "G21"


@dataclass(frozen=True)
class Transition:
    """A state change (or an action such as 'open_gripper' / 'confirm_object')."""

    t: float
    source: str
    target: str
    gesture: str
    kind: str = "state"  # 'state' or 'action'

    def as_dict(self) -> dict[str, object]:
        return {
            "t": round(self.t, 4),
            "from": self.source,
            "to": self.target,
            "gesture": self.gesture,
            "kind": self.kind,
        }


@dataclass(frozen=True)
class Selection:
    """What an indication produced: the object's and the target's points on the table (world, m)."""

    object_point: NDArray[np.float64]
    target_point: NDArray[np.float64]
    t_object: float
    t_target: float


@dataclass
class _Dwell:
    anchor: NDArray[np.float64] | None = None
    since: float = 0.0

    def reset(self) -> None:
        self.anchor = None


@dataclass
class ModeFSM:
    """The gesture-driven mode machine. Feed it :meth:`step` once per tick.

    Parameters
    ----------
    dwell_s : how long the pointed spot must stay put to confirm it (s).
    dwell_radius : how far it may wander meanwhile (m).
    """

    dwell_s: float = 1.0
    dwell_radius: float = 0.03
    state: State = "recognition"
    on_selection: list[Callable[[Selection], None]] = field(default_factory=list)
    transitions: list[Transition] = field(default_factory=list)
    selections: list[Selection] = field(default_factory=list)
    pointed: NDArray[np.float64] | None = None
    object_point: NDArray[np.float64] | None = None
    _object_t: float = 0.0
    _resume: State = "recognition"
    _dwell: _Dwell = field(default_factory=_Dwell)
    reanchor: bool = False  # set when mapping (re)starts: the mapper forgets the old hand sample
    _last_gesture: str = ""
    _g1_latched: bool = False  # after a selection, G1 must be released before indicating again

    def _go(self, t: float, target: State, gesture: str) -> None:
        if target == self.state:
            return
        self.transitions.append(Transition(t, self.state, target, gesture))
        if target == "mapping":
            self.reanchor = True
        # a dwell counts only time spent pointing: leaving indicative, also for hold, restarts it
        self._dwell.reset()
        self.pointed = None
        self.state = target

    def _action(self, t: float, name: str, gesture: str) -> None:
        self.transitions.append(Transition(t, self.state, name, gesture, kind="action"))

    def step(self, t: float, gesture: str, pointed: NDArray[np.float64] | None = None) -> list[str]:
        """Advance with the current (debounced) gesture and, when pointing, the pointed spot.

        Returns the actions of this tick: ``'open_gripper'``, ``'confirm_object'``,
        ``'confirm_target'``.
        """
        n_before = len(self.transitions)
        last, self._last_gesture = self._last_gesture, gesture
        if gesture == NO_HAND:
            if self.state != "hold":
                self._resume = self.state
                self._go(t, "hold", gesture)
            return []
        if self.state == "hold":
            self._go(t, self._resume, gesture)
            if self.state == "mapping":
                self.reanchor = True
        if gesture == "G4" and last != "G4":  # on showing it, not every tick
            self._action(t, "open_gripper", gesture)
        if gesture != "G1":
            self._g1_latched = False
        if self.state == "recognition":
            if gesture == "G1" and not self._g1_latched:
                self._go(t, "indicative", gesture)
            elif gesture == "G2":
                self._go(t, "mapping", gesture)
        elif self.state == "indicative":
            if gesture == "G2":
                self._go(t, "mapping", gesture)
            elif gesture == "G3":
                self.object_point = None
                self._go(t, "recognition", gesture)
            elif gesture == "G1":
                self._indicate(t, pointed)
            else:
                self._dwell.reset()
                self.pointed = None
        elif self.state == "mapping":
            if gesture == "G3":
                self._go(t, "recognition", gesture)
        return [tr.target for tr in self.transitions[n_before:] if tr.kind == "action"]

    def _indicate(self, t: float, pointed: NDArray[np.float64] | None) -> None:
        self.pointed = pointed
        d = self._dwell
        if pointed is None:
            d.reset()
            return
        if d.anchor is None or float(np.linalg.norm(pointed - d.anchor)) > self.dwell_radius:
            d.anchor, d.since = np.asarray(pointed, float).copy(), t
            return
        if t - d.since + 1e-9 < self.dwell_s:
            return
        spot = d.anchor.copy()
        d.reset()
        if self.object_point is None:
            self.object_point, self._object_t = spot, t
            self._action(t, "confirm_object", "G1")
            return
        if float(np.linalg.norm(spot - self.object_point)) <= self.dwell_radius:
            return  # still on the object: the target must be another spot
        sel = Selection(self.object_point, spot, self._object_t, t)
        self._action(t, "confirm_target", "G1")
        self.selections.append(sel)
        self.object_point = None
        self._g1_latched = True
        self._go(t, "recognition", "G1")
        for cb in self.on_selection:
            cb(sel)
