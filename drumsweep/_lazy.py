"""Public names of a package imported on first use (PEP 562), so that ``import drumsweep``,
``drumsweep --help`` and the checks of a spec load none of numba, xarray, pandas or dask.

A package calls :func:`attach` with its table ``{name: "module:attribute"}`` (``"module"``
for a submodule), modules relative to the package; ``from drumsweep import run`` and
``drumsweep.run`` import ``drumsweep.runner`` then, and the name is kept in the package.
"""

from __future__ import annotations

import importlib
import importlib.util
import sys
import types
from collections.abc import Mapping
from typing import Any


class LazyPackage(types.ModuleType):
    """A package whose names in its table are imported when first looked up."""

    def _where(self, name: str) -> tuple[str, str]:
        """The absolute module and the attribute (``""``: the module) of a name of the table."""
        module, _, attr = self.__dict__["_lazy_names"].get(name, "").partition(":")
        return (importlib.util.resolve_name(module, self.__name__) if module else ""), attr

    def __getattr__(self, name: str) -> Any:
        module, attr = self._where(name)
        if not module:
            raise AttributeError(f"module {self.__name__!r} has no attribute {name!r}")
        value = importlib.import_module(module)
        if attr:
            value = getattr(value, attr)
        setattr(self, name, value)
        return value

    def __dir__(self) -> list[str]:
        return sorted({*super().__dir__(), *self.__dict__["_lazy_names"]})

    def __setattr__(self, name: str, value: Any) -> None:
        # importing a submodule binds it to its name in the package: where that name is the
        # submodule's function (drumsweep.orchestrator.refine), the function keeps it, as
        # when the package imported the function at its top
        module, attr = self._where(name)
        if attr and isinstance(value, types.ModuleType) and value.__name__ == module:
            value = getattr(value, attr)
        super().__setattr__(name, value)


def attach(package: str, names: Mapping[str, str]) -> None:
    """Import each name of ``names`` into the package ``package`` when it is first used."""
    module = sys.modules[package]
    module.__dict__["_lazy_names"] = dict(names)
    module.__class__ = LazyPackage
