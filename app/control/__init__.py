"""The server-side control loop (loop.py), as a package."""

from backend.interface import ArmRefused

from .loop import MAX_DRIVE_DURATION, REQUEST_DEADLINE, ControlLoop, EStopLatched, twist_from_icr

__all__ = ["MAX_DRIVE_DURATION", "REQUEST_DEADLINE", "ArmRefused", "ControlLoop", "EStopLatched", "twist_from_icr"]
