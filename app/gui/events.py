"""Running a viser GUI event's request on the control loop: the tab's lease source, and a
refusal told to that tab."""

from __future__ import annotations

import logging
from collections.abc import Callable
from typing import Any

log = logging.getLogger(__name__)


def call_port(event: Any, action: str, fn: Callable, *args, **kwargs) -> bool:
    """Run one ControlPort request for a GUI event; tell that tab why if it is refused.

    The control loop refuses with ValueError (bad input) or RuntimeError (e.g. another client
    holds the lease); those become a notification in the tab, not a crash of viser's pool.
    """
    try:
        fn(*args, **kwargs)
        return True
    except (ValueError, RuntimeError) as error:
        log.info("viser %s refused: %s", action, error)
        client = getattr(event, "client", None)
        if client is not None:
            client.add_notification(f"Cannot {action}", str(error), auto_close_seconds=5.0, color="red")
        return False


def source_of(event: Any) -> str:
    """The lease source name for a viser tab: "viser:<client id>"."""
    client_id = getattr(event, "client_id", None)
    return f"viser:{client_id if client_id is not None else 'server'}"
