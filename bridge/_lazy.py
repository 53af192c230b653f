"""A package's public face imported on use (PEP 562).

A package whose ``__init__`` imports its modules makes every import of any of its modules
pay for all of them: a batch worker that needs ``bridge.pipeline.runs`` would import the
simulation, numba, pandas and pydantic first. :func:`lazy_face` gives the package a module
``__getattr__`` and ``__dir__`` that import a public name's module when the name is first
read; ``from package import name`` works unchanged, and type checkers see the names through
the package's ``if TYPE_CHECKING:`` imports. It imports nothing but :mod:`importlib`
(loaded by the interpreter already): ``python -m bridge.cli`` imports it before the command
line can catch a Ctrl-C.
"""

from __future__ import annotations

import importlib

TYPE_CHECKING = False  # typing.TYPE_CHECKING without importing typing (start-up time)
if TYPE_CHECKING:
    from collections.abc import Callable, Mapping
    from typing import Any


def lazy_face(package: str, owners: Mapping[str, str]
              ) -> tuple[Callable[[str], Any], Callable[[], list[str]]]:
    """The ``(__getattr__, __dir__)`` of ``package`` whose public names live in ``owners``.

    Args:
        package: The package's ``__name__``.
        owners: Public name -> the absolute name of the module that defines it; a name owned
            by ``f"{package}.{name}"`` is that submodule itself.
    """

    def getattr_(name: str) -> Any:
        owner = owners.get(name)
        if owner is None:
            raise AttributeError(f"module {package!r} has no attribute {name!r}")
        module = importlib.import_module(owner)
        return module if owner == f"{package}.{name}" else getattr(module, name)

    def dir_() -> list[str]:
        return sorted(owners)

    return getattr_, dir_
