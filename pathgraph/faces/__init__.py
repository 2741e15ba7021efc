"""The faces: ``pathgraph.Library``, the command line, the HTTP service and its planning processes,
figures, the demo and the paper's example. Nothing below imports them."""
