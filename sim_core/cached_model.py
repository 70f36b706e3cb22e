"""A pydantic model whose ``functools.cached_property`` values are derived from its fields."""
from __future__ import annotations

from functools import cached_property
from typing import Any, ClassVar

from pydantic import BaseModel


class CachedDerivedModel(BaseModel):
    """A pydantic model that caches values derived from its fields with ``functools.cached_property``.

    pydantic's ``model_copy(update=...)`` copies the instance ``__dict__``, where such values live,
    so without this a copy with a new ``plant`` would keep the vehicle derived from the old one
    (a Monte Carlo member would fly the nominal plant). A copy drops each cached value whose
    fields the update touches and derives it again on first use; ``derived_from`` names those
    fields per cached property (one it does not name is dropped by any update).
    """

    derived_from: ClassVar[dict[str, tuple[str, ...]]] = {}

    def is_derived(self, name: str) -> bool:
        """Whether the cached property ``name`` holds a value already (reading it would not compute it).

        Parameters
        ----------
        name : str
            A cached property of the model.

        Returns
        -------
        bool
        """
        return name in self.__dict__

    def model_copy(self, *, update: dict[str, Any] | None = None, deep: bool = False) -> Any:
        """pydantic's copy, less the cached values derived from the fields ``update`` touches.

        Parameters
        ----------
        update : dict, optional
            Field values of the copy.
        deep : bool
            Copy the fields deeply.

        Returns
        -------
        CachedDerivedModel
            The copy (of the same class).
        """
        copy = super().model_copy(update=update, deep=deep)
        if update:
            for name in _cached_properties(type(self)):
                fields = self.derived_from.get(name)
                if fields is None or not update.keys().isdisjoint(fields):
                    copy.__dict__.pop(name, None)
        return copy


def _cached_properties(cls: type) -> tuple[str, ...]:
    names = _CACHED_NAMES.get(cls)
    if names is None:
        names = tuple(name for klass in cls.__mro__ for name, value in vars(klass).items()
                      if isinstance(value, cached_property))
        _CACHED_NAMES[cls] = names
    return names


_CACHED_NAMES: dict[type, tuple[str, ...]] = {}
