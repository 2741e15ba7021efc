"""The optional extras (pyproject.toml's optional-dependencies) and the check a face makes before it uses one."""

from __future__ import annotations

import importlib

from pathgraph.errors import MissingExtraError

#: Each extra and the modules the faces that need it import. The core (``import pathgraph``,
#: ``pathgraph.Library``, ``pathgraph plan/build/info``) imports none of them.
EXTRAS = {
    "service": ("fastapi", "uvicorn", "prometheus_client"),  # pathgraph serve, pathgraph.faces.service
    "dask": ("dask", "distributed"),  # library builds on a Dask cluster (--scheduler)
    "plot": ("matplotlib",),  # pathgraph demo, paper-example, plan --plot, pathgraph.faces.plotting
    "dae": ("collada",),  # COLLADA collision meshes (pathgraph/geometry/meshes.py); OBJ and STL need nothing
    "view": ("meshcat", "umsgpack"),  # the 3-D view of a plan: pathgraph view, plan --html, Library.view
    "ros2": ("rosbags",),  # rosbag2 output: pathgraph plan --bag, pathgraph.plans.ros2.write_bag
}


def require_extra(extra: str, what: str) -> None:
    """Import every module of ``extra``, or raise :class:`MissingExtraError` "``what`` needs the ``extra``
    extra: pip install 'pathgraph[``extra``]'" (``what``: the command or module that needs it)."""
    for module in EXTRAS[extra]:
        try:
            importlib.import_module(module)
        except ImportError as exc:
            raise MissingExtraError(
                f"{what} needs the {extra} extra: pip install 'pathgraph[{extra}]'", name=module
            ) from exc
