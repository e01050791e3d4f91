"""Explicit, typed registries: `@REG.register("name")`, `REG.get("name")`, `REG.names()`."""

from __future__ import annotations

from collections.abc import Callable, Iterator

from pipeline.errors import InputError, UnknownNameError


class Registry[T]:
    """A named collection of factories or objects of one role (encoders, suites, conditions...)."""

    def __init__(self, what: str) -> None:
        self.what = what
        self._items: dict[str, T] = {}

    def register(self, name: str) -> Callable[[T], T]:
        """Decorator that registers `obj` under `name`; a name can be registered once."""

        def decorate(obj: T) -> T:
            if name in self._items:
                raise InputError(f"{self.what} {name!r} is already registered")
            self._items[name] = obj
            return obj

        return decorate

    def add(self, name: str, obj: T) -> None:
        """Register `obj` under `name` without a decorator."""
        self.register(name)(obj)

    def get(self, name: str) -> T:
        """The item registered as `name`; an unknown name lists the known ones."""
        try:
            return self._items[name]
        except KeyError:
            known = ", ".join(sorted(self._items)) or "(none)"
            raise UnknownNameError(f"unknown {self.what} {name!r}; known: {known}") from None

    def names(self) -> tuple[str, ...]:
        """All registered names, in registration order."""
        return tuple(self._items)

    def __contains__(self, name: object) -> bool:
        return name in self._items

    def __iter__(self) -> Iterator[str]:
        return iter(self._items)

    def __len__(self) -> int:
        return len(self._items)
