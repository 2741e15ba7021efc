"""numba's BLAS and LAPACK without scipy.linalg's package: ~0.3 s off the first kernel of every process.

numba binds ``np.dot``, ``@`` and ``np.linalg`` in compiled code to the BLAS and LAPACK that scipy exports
as the Cython modules ``scipy.linalg.cython_blas`` and ``scipy.linalg.cython_lapack``, and it imports the
first one when its numpy registries load, before any kernel runs, cached or not (``numba.np.arraymath``:
``_HAVE_BLAS = _check_blas()``). Importing ``scipy.linalg.cython_blas`` runs ``scipy.linalg``'s
``__init__`` first, which imports scipy's array-API layer (``scipy._lib._util``: it walks numpy's
attributes, importing ``numpy.f2py``, and parses hundreds of docstrings): 0.31-0.33 s on this machine,
against 0.03 s for the two extension modules themselves.

:func:`register` (run when this module is imported, as ``import pathgraph`` does first) loads both
extension modules from scipy's files under their own names into ``sys.modules`` before numba asks: numba
finds them there and reads the same ``__pyx_capi__`` function pointers as it would otherwise, and the
package's ``__init__`` is not run. A later ``import scipy.linalg`` (anyone's) runs it then and finds these
modules registered: one copy of each, as an ordinary import makes. Where anything is unusual — scipy
missing, its files elsewhere, numba's registries loaded already — nothing is done and numba imports
scipy.linalg itself, as before. Set ``PATHGRAPH_SCIPY_BLAS=package`` to keep the ordinary import.
"""

from __future__ import annotations

import importlib.machinery
import importlib.util
import os
import sys

_MODULES = ("scipy.linalg.cython_blas", "scipy.linalg.cython_lapack")


def register() -> bool:
    """Load scipy's BLAS and LAPACK Cython modules without ``scipy.linalg``'s ``__init__`` (the module
    docstring); True if both are registered now (or were imported already), False where nothing was done."""
    if os.environ.get("PATHGRAPH_SCIPY_BLAS") == "package":
        return False
    if all(name in sys.modules for name in _MODULES):
        return True
    if "scipy.linalg" in sys.modules or "numba.np.arraymath" in sys.modules:
        return False  # imported already, or numba has asked already: nothing to save
    try:
        spec = importlib.util.find_spec("scipy")
        if spec is None or spec.origin is None:
            return False
        folder = os.path.join(os.path.dirname(spec.origin), "linalg")
        suffixes = importlib.machinery.EXTENSION_SUFFIXES
        loaded = {}
        for name in _MODULES:
            base = os.path.join(folder, name.rsplit(".", 1)[1])
            path = next((base + s for s in suffixes if os.path.isfile(base + s)), None)
            if path is None:
                return False
            loader = importlib.machinery.ExtensionFileLoader(name, path)
            module_spec = importlib.util.spec_from_file_location(name, path, loader=loader)
            module = importlib.util.module_from_spec(module_spec)
            module_spec.loader.exec_module(module)
            loaded[name] = module
    except Exception:  # noqa: BLE001 - any surprise: numba imports scipy.linalg itself, as without this module
        return False
    sys.modules.update(loaded)
    return True


register()  # on import: pathgraph/__init__.py imports this module before anything runs a kernel
