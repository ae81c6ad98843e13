"""The bottom layer of the toolkit, used by every other and using none: process-wide behaviour
(``runtime``), files written so that nothing is lost (``files``), strict JSON (``jsonout``) and
executors (``parallel``, with its Dask plugins in ``dask_plugins``)."""

from __future__ import annotations

import functools


@functools.cache
def version() -> str:
    """The installed toolkit's version ("0+unknown" in a source tree that was never installed)."""
    from importlib.metadata import PackageNotFoundError
    from importlib.metadata import version as installed

    try:
        return installed("rprs")
    except PackageNotFoundError:
        return "0+unknown"


__all__ = ["version"]
