"""One router registry: every router the API and the viewer relay define is in
app.api.routes.ROUTERS (app.server includes what it lists, and nothing else)."""

from __future__ import annotations

import importlib
import pkgutil

from fastapi import APIRouter

import app.api.routes
from app import relay
from app.api.routes import ROUTERS


def defined_routers() -> list[tuple[str, APIRouter]]:
    """(module.name, router) for every APIRouter a route module or the relay defines."""
    modules = [relay] + [
        importlib.import_module(f"app.api.routes.{info.name}")
        for info in pkgutil.iter_modules(app.api.routes.__path__)
    ]
    return [
        (f"{module.__name__}.{name}", value)
        for module in modules
        for name, value in vars(module).items()
        if isinstance(value, APIRouter)
    ]


def test_every_defined_router_is_registered():
    missing = [
        name
        for name, router in defined_routers()
        if not any(router is listed for listed in ROUTERS)
    ]
    assert not missing, f"routers defined but not in app.api.routes.ROUTERS: {missing}"
