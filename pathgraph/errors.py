"""The exceptions pathgraph raises. Every error a caller can cause is a :class:`PathgraphError`."""

from __future__ import annotations


class PathgraphError(Exception):
    """Base class of every error pathgraph raises on purpose."""


class InputError(PathgraphError, ValueError):
    """An argument is malformed: wrong shape, non-finite, out of range, inconsistent."""


class RobotError(InputError):
    """A robot cannot be loaded or its limits are unusable."""


class PathError(InputError):
    """A path is malformed or evaluated outside its interval."""


class InfeasibleError(PathgraphError):
    """A request is well formed but no motion satisfies the limits (e.g. a start outside the set)."""


class BindError(PathgraphError):
    """The service cannot listen on its address: the port is in use, the host is not this machine's, or
    binding is not permitted."""


class MissingExtraError(PathgraphError, ImportError):
    """A part of pathgraph is used without the optional extra it needs (pyproject.toml's
    optional-dependencies: ``service``, ``dask``, ``plot``); the message names the extra and how to install it,
    ``name`` the module that could not be imported. The command line exits 2, as for bad input."""
