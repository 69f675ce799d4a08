"""Controllers: one interface (:class:`Controller`), many implementations."""

from app.control.base import ControlInput, Controller, IdleController

__all__ = ["ControlInput", "Controller", "IdleController"]
