"""The browser app: a viser server over a live MuJoCo simulation.

- :mod:`app.ui.runner`: the physics thread (real time, command queue, snapshots).
- :mod:`app.ui.teleop`: the manual-drive controller (hold to drive, 0.5 s timeout, ramps).
- :mod:`app.ui.scene`: the 3D scene and its sync from a snapshot.
- :mod:`app.ui.drawing`: drawing a path with mouse clicks.
- :mod:`app.ui.clients`: the multi-client control lock.
- :mod:`app.ui.actions`: every user action, checked against the lock and clamped.
- :mod:`app.ui.panels`: the GUI of one browser client.
- :mod:`app.ui.teleop_link`: the teleop page (``/teleop``: hold-to-drive, gamepad, phone).
- :mod:`app.ui.server`: ``python -m app serve``.
- :mod:`app.ui.wsclient` / :mod:`app.ui.bench`: a headless viser client and the UI bench.
"""
