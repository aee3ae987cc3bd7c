"""A registry that its package's modules fill: each module registers its entry when imported, and the
first read imports every module of the package. So a new entry is a new module there and nothing else.

Used for the visibility methods, the place-recognition baselines and the 3D view's layers.
"""

from __future__ import annotations

import importlib
import pkgutil
import threading
from collections.abc import Callable, Iterable
from typing import Any, Generic, TypeVar

T = TypeVar("T")


class Registry(Generic[T]):
    def __init__(
        self,
        package: str,
        path: Iterable[str],
        what: str,
        name_of: Callable[[T], str],
        sort_key: Callable[[T], Any] | None = None,
    ):
        """``package`` and ``path``: the package's ``__name__`` and ``__path__``; ``what``: its entries in
        words, plural, for errors; ``sort_key``: the listing order (by name when not given)."""
        self._package, self._path, self._what = package, list(path), what
        self._name_of = name_of
        self._sort_key = sort_key or name_of
        self._entries: dict[str, T] = {}
        self._lock = threading.Lock()
        self._discovered = False

    def register(self, entry: T) -> T:
        """Add ``entry`` (a module of the package calls it once, at import); returns it, so it decorates."""
        name = self._name_of(entry)
        if name in self._entries and self._entries[name] is not entry:
            raise ValueError(f"two {self._what} are called {name!r}")
        self._entries[name] = entry
        return entry

    def entries(self) -> dict[str, T]:
        """Every entry by name, in listing order."""
        with self._lock:
            if not self._discovered:
                for info in pkgutil.iter_modules(self._path):
                    importlib.import_module(f"{self._package}.{info.name}")
                self._discovered = True
        return dict(sorted(self._entries.items(), key=lambda kv: self._sort_key(kv[1])))
