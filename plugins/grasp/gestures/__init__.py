"""Gesture teleoperation planners (seed 004): the mode FSM, the Leap geometry, mapping and
pick-and-place."""
