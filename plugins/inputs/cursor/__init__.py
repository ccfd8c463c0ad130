"""Cursor inputs of sparse control: the mouse window, scripted and simulated users, replays
and an external decoder over UDP."""
