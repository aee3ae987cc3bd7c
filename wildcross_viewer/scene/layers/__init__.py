"""The 3D view's layers, one module each, behind one small protocol.

A layer has a ``key``, a ``label`` (its toggle in the panel), says whether it changes with the selected
frame (``per_frame``) or only with the environment, and ``draw()``s itself into its session's client:
it makes its handles the first time and updates them in place afterwards (viser sends only what
changed). Each module registers its class with :func:`register`; sessions and the panel read
:func:`layer_classes`. A new layer is a new module in this package.
"""

from __future__ import annotations

from collections.abc import Iterable
from typing import TYPE_CHECKING, Any, ClassVar

from ...registry import Registry

if TYPE_CHECKING:
    from ..session import Session


class Layer:
    key: ClassVar[str]
    label: ClassVar[str]
    per_frame: ClassVar[bool] = True  # False: drawn when the environment changes (and on request)
    order: ClassVar[int] = 100  # where its toggle is listed (lower first)

    def __init__(self, session: Session):
        self.session = session
        self.visible = True

    def draw(self) -> None:
        """Make or update the handles for the session's environment and frame (under its lock)."""
        raise NotImplementedError

    def handles(self) -> Iterable[Any]:
        """The viser handles this layer owns."""
        return ()

    def show(self, visible: bool) -> None:
        """The layer's toggle."""
        self.visible = visible
        for h in self.handles():
            h.visible = visible

    def clear(self) -> None:
        """Remove every handle (the environment changed, or the client left)."""
        for h in list(self.handles()):
            h.remove()


_LAYERS: Registry[type[Layer]] = Registry(__name__, __path__, "3D layers", lambda c: c.key, lambda c: (c.order, c.key))
register = _LAYERS.register  # each module of this package decorates its class with it


def layer_classes() -> list[type[Layer]]:
    """Every registered layer, in listing order."""
    return list(_LAYERS.entries().values())
