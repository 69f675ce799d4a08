"""Session recording at 50 Hz, export (MCAP, ROS 1 bag, CSV) and replay.

- :mod:`app.session.format`: the session file (``.session.jsonl``), :func:`load_session`.
- :mod:`app.session.recorder`: :class:`Recorder`, an episode listener that writes as it goes.
- :mod:`app.session.export`: ``python -m app export``; MCAP, ROS 1 bag and CSV writers.
- :mod:`app.session.replay`: :class:`Replay`, frames by index or time for the browser.
- :mod:`app.session.topics`: the ROS topic names, types and array layouts.
"""

from app.session.format import SESSION_SUFFIX, Session, SessionError, load_session

__all__ = ["SESSION_SUFFIX", "Session", "SessionError", "load_session"]
