"""Setpoint controllers: one batched call turns the fleet's state into velocity setpoints."""

from server.control.base import Controller, FleetObservation
from server.control.guidance import GuidanceController


def make_controller(name: str) -> Controller:
    """The controller called ``name`` (see ``Settings.controller``)."""
    if name == "guidance":
        return GuidanceController()
    raise ValueError(f"unknown controller {name!r}; known: guidance")


__all__ = ["Controller", "FleetObservation", "GuidanceController", "make_controller"]
