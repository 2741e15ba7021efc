"""The ``pathgraph`` command line.

Exit codes: 0 success; 2 bad input or environment (one line on stderr: a bad ``--robot``, ``--joint-limits``
file, ..., or a missing optional extra: "pathgraph serve needs the service extra: pip install 'pathgraph[service]'");
3 no feasible motion (``plan``: no plan exists, the reason on stderr); 4 ``serve`` cannot listen on
``--host``/``--port`` (the port in use, ...; one line on stderr); 1 internal error; 130 interrupted.

Joint lists may start with a minus: ``--start -0.3,-0.785,...`` is read as ``--start=-0.3,-0.785,...`` (so is
``--goal-pose``). ``plan``'s targets (``--start``, ``--goal``, ``--goal-pose``, ``--frame``, ``--request``, named
states) are read by pathgraph/faces/moveit.py.
"""

from __future__ import annotations

import argparse
import contextlib
import os
import re
import sys

from pathgraph import __version__
from pathgraph._extras import require_extra
from pathgraph._text import plural
from pathgraph._validate import optional_positive_int, positive_int
from pathgraph.errors import BindError, InfeasibleError, MissingExtraError, PathgraphError

EXIT_OK, EXIT_INTERNAL, EXIT_INPUT, EXIT_INFEASIBLE = 0, 1, 2, 3
EXIT_ADDRESS = 4
#: Options whose value is a comma-separated list of numbers, which may start with a minus.
NUMBER_LISTS = ("--start", "--goal", "--goal-pose")
_NEGATIVE = re.compile(r"-[0-9.]")


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # one line, exit 2, like every other bad input
        sys.stderr.write(f"pathgraph: {message}\n")
        sys.exit(EXIT_INPUT)


def number_list_argv(argv: list[str]) -> list[str]:
    """``argv`` with ``--start -0.3,...`` (any option of :data:`NUMBER_LISTS` followed by a value that starts
    with '-' and a digit or '.') joined into ``--start=-0.3,...``, which argparse does not take for an option."""
    out: list[str] = []
    k = 0
    while k < len(argv):
        arg = argv[k]
        if arg == "--":
            out += argv[k:]
            break
        if arg in NUMBER_LISTS and k + 1 < len(argv) and _NEGATIVE.match(argv[k + 1]):
            out.append(f"{arg}={argv[k + 1]}")
            k += 2
        else:
            out.append(arg)
            k += 1
    return out


def _output_file(flag: str, out: str | None) -> None:
    """A PathgraphError unless ``out`` (if given) can be written as a file: not a directory, its folder exists."""
    if out is None:
        return
    if os.path.isdir(out):
        raise PathgraphError(f"{flag} {out} is a directory")
    parent = os.path.dirname(os.path.abspath(out))
    if not os.path.isdir(parent):
        raise PathgraphError(f"{flag}: directory {parent} does not exist")


def _demo(args) -> int:
    require_extra("plot", "pathgraph demo")
    from pathgraph.faces.demo import run_demo

    out = args.out
    _output_file("--out", out)
    info = run_demo(out, n_grid=args.n_grid)
    lo, hi = info["slice_at_0.5"]
    ratio = info["dense_limit_ratio"]
    print(
        f"time-optimal duration {info['time_optimal_s']:.4f} s; λ = 0.5: {info['lambda_0.5_s']:.4f} s; "
        f"W(R, 0.5) = [{lo:.4f}, {hi:.4f}] 1/s"
    )
    # limit_ratio: the largest torque, speed or acceleration over its limit, sampled 10x finer than the grid
    verdict = (
        f"{100 * (ratio - 1):.1f} % over, since the sets check the limits at the grid points only "
        f"(overshoot.safe_margin removes it)"
        if ratio > 1
        else "within them"
    )
    print(
        f"between grid points (sampled 10 times finer) the time-optimal motion reaches {ratio:.4f} × its "
        f"limits at most: {verdict}"
    )
    print(f"wrote {out}")
    return EXIT_OK


def _paper_example(args) -> int:
    require_extra("plot", "pathgraph paper-example")  # before the example runs, not after
    from pathgraph.faces.paper import figures, report, run

    if os.path.exists(args.out_dir) and not os.path.isdir(args.out_dir):
        raise PathgraphError(f"--out-dir {args.out_dir} exists and is not a directory")
    example = run(n_grid=args.n_grid)
    print(report(example))
    for path in figures(example, args.out_dir):
        print(f"wrote {path}")
    return EXIT_OK


def _load_robot(name: str, srdf: str | None, joint_limits: str | None = None):
    """The robot of ``--robot`` (robot.robot_by_name) and the name the library stores (a URDF's absolute path)."""
    from pathgraph.geometry.robot import is_urdf_path, robot_by_name

    return (
        robot_by_name(name, srdf=srdf, joint_limits=joint_limits),
        os.path.abspath(name) if is_urdf_path(name) else name,
    )


def _build(args) -> int:
    if args.scheduler is not None:
        require_extra("dask", "pathgraph build --scheduler")
    from library_builders.build import BuildOptions, build_library
    from pathgraph.geometry.scene import Scene
    from pathgraph.geometry.tasks import load_tasks

    robot, name = _load_robot(args.robot, args.srdf, args.joint_limits)
    scenes = [Scene.from_file(f) for f in args.scene or ()]
    tasks = [t for f in args.tasks or () for t in load_tasks(f, robot)]
    positive_int(args.primitives, "--primitives")
    optional_positive_int(args.workers, "--workers")
    options = BuildOptions(
        primitives=args.primitives,
        seed=args.seed,
        n_grid=args.n_grid,
        resolution=args.resolution,
        scenes=scenes,
        tasks=tasks,
    )
    summary = build_library(
        robot, args.out, options, workers=args.workers or 1, scheduler=args.scheduler, progress=True, robot_name=name
    )
    sw = summary.switches
    print(
        f"{'resumed' if summary.resumed else 'built'} {summary.path}: {plural(summary.primitives, 'primitive')} "
        f"(requested {summary.requested}), switches {sw['at_speed']} at speed / {sw['stop_only']} stop-only, "
        f"{summary.seconds:.1f} s"
    )
    print(f"digest {summary.digest}")
    return EXIT_OK


def _info(args) -> int:
    import json
    from pathgraph.library.data import library_info

    info = library_info(args.file, verify=args.verify)
    if args.json:
        print(json.dumps(info, indent=2, sort_keys=True))
    else:
        sw = info["switches"]
        print(f"{info['path']}: robot {info['robot']} ({info['dof']} joints, identity {info['robot_identity']})")
        print(
            f"  primitives {info['primitives']} of {info['requested']} requested ({plural(info['chains'], 'chain')} "
            f"of two edges, {info['user_primitives']} user, learned {info.get('learned', 0)}), "
            f"{plural(info['vertices'], 'roadmap vertex', 'roadmap vertices')}"
        )
        print(f"  switches   {sw['at_speed']} at speed, {sw['stop_only']} stop-only")
        wc = info.get("workcell")
        if wc and (wc["scenes"] > 1 or wc["tasks"]):
            print(f"  workcell: {plural(wc['scenes'], 'scene')}, {plural(wc['tasks'], 'task')}")
        else:
            print(f"  scene      {info['scene'] or 'none (serves any scene, checked at query time)'}")
        ix = info.get("sweep")
        if ix:
            print(
                f"  index      swept volume: {ix['primitives']} primitives, {ix['bytes_per_primitive']:.0f} B per "
                f"primitive, voxels {ix['voxel']} / {ix['inner_voxel']} m"
                + ("" if ix["complete"] else " (unfinished: run pathgraph index)")
            )
        else:
            print("  index      none (pathgraph index FILE adds one)")
        print(f"  complete   {str(info['complete']).lower()}")
        print(f"  digest     {info['digest']}" + (" (verified: recomputed from the contents)" if args.verify else ""))
        frame = info.get("ee_frame") or "the model's last frame"
        print(f"  ee frame   {frame} (what plan --goal-pose places; --frame another)")
        _print_limits(info)
        _print_geometry(info)
    return EXIT_OK


def _print_geometry(info: dict) -> None:
    """The collision geometry the library was built with: its digest, and per mesh how pinocchio's load
    compared with the file (triangles in the file, loaded, agreeing; rebuilt from the file or not)."""
    geo = info.get("collision_geometry")
    if geo is None:
        print("  geometry   not recorded (built before collision geometry was checked against its files)")
        return
    report = geo.get("report") or ()
    meshes = [e for e in report if e.get("file")]
    rebuilt = geo.get("rebuilt") or []
    print(
        f"  geometry   digest {geo['digest']}: {plural(len(meshes), 'mesh', 'meshes')}, "
        f"{plural(len(report) - len(meshes), 'primitive')}; "
        + (f"rebuilt from the files: {', '.join(rebuilt)}" if rebuilt else "pinocchio's load equals the files")
    )
    for e in meshes:
        print(
            f"    {e['geometry']}: {os.path.basename(e['file'])}, {e['triangles_file']} triangles, "
            f"{e['triangles_loaded']} loaded, {e['triangles_agree']} agree{', rebuilt' if e.get('rebuilt') else ''}"
        )


def _print_limits(info: dict) -> None:
    """The limits in force per joint: torque bounds, velocity, acceleration, jerk ("none" where absent)."""
    lim = info.get("limits") or {}
    names = info.get("joint_names") or [f"joint {j + 1}" for j in range(info["dof"])]
    num = lambda v: "none" if v is None else f"{v:.6g}"  # noqa: E731
    col = lambda key, j: "none" if lim.get(key) is None else num(lim[key][j])  # noqa: E731
    print(
        "  limits     joint: torque [lower, upper] N·m, velocity rad/s, acceleration rad/s², jerk rad/s³"
        + ("" if lim.get("position_lower") is None else ", position [lower, upper] rad")
    )
    for j, name in enumerate(names):
        torque = (
            "none"
            if lim.get("torque_lower") is None
            else f"[{num(lim['torque_lower'][j])}, {num(lim['torque_upper'][j])}]"
        )
        line = (
            f"    {name}: torque {torque}, velocity {col('velocity', j)}, acceleration "
            f"{col('acceleration', j)}, jerk {col('jerk', j)}"
        )
        if lim.get("position_lower") is not None:
            line += f", position [{num(lim['position_lower'][j])}, {num(lim['position_upper'][j])}]"
        print(line)
    extra = [f"{k} {num(lim[k])}" for k in ("energy", "ee_speed") if lim.get(k) is not None]
    if extra:
        print(f"  limits     {', '.join(extra)}")


def _index(args) -> int:
    import time
    from pathgraph.faces.facade import library_robot
    from pathgraph.library.storage import LibraryFile
    from pathgraph.library.sweep import SweepParams, index_library

    if not (os.access(args.file, os.W_OK) and os.access(os.path.dirname(os.path.abspath(args.file)), os.W_OK)):
        if os.path.isfile(args.file):
            raise PathgraphError(f"{args.file} cannot be written (the file and its folder must be writable)")
    lib = LibraryFile.open(args.file)
    try:
        robot = library_robot(lib.meta("params"))
        t = time.perf_counter()
        index_library(lib, robot, SweepParams(voxel=args.voxel, inner_voxel=args.inner_voxel))
        n, size = lib.sweep_size()
    finally:
        lib.close()
    from pathgraph.library.data import write_sidecar

    write_sidecar(args.file, robot)  # the new index's arrays, as an open reads them
    print(
        f"indexed {args.file}: {plural(n, 'primitive')}, {size / max(n, 1):.0f} B per primitive, "
        f"{time.perf_counter() - t:.1f} s"
    )
    return EXIT_OK


def _plan(args) -> int:
    if args.plot:
        require_extra("plot", "pathgraph plan --plot")  # before planning, not after
    _check_exports(args)  # --html, --ros2, --bag
    from pathgraph.faces.drawing import Drawing, plan_figure
    from pathgraph.faces.facade import Library
    from pathgraph.faces.moveit import PlanTargets
    from pathgraph.library.data import stored_params
    from planners.warmup import warm_kernels

    # the input checked before the library is loaded (seconds, for a large one): values, outputs, joint count
    targets = PlanTargets.of(args)  # --start, --goal, --goal-pose, --frame, --request, checked together
    for flag, out in (("--out", args.out), ("--plot", args.plot), ("--csv", args.csv)):
        _output_file(flag, out)
    from planners.options import PlanOptions
    from pathgraph.geometry.scene import Scene

    fields = {"dt": args.dt, "profile": args.profile}  # --timeout: default 5 s, or the request's budget
    fields.update({} if args.timeout is None else {"timeout": args.timeout})
    PlanOptions.of(**fields)  # --dt, --timeout, --profile
    scene = None if args.scene is None else Scene.of(args.scene)  # a malformed scene file, before the library
    targets.check_counts(stored_params(args.library))
    # --plot: matplotlib imported and the figure drawn in a forked process while this one plans (before any
    # thread starts here; pathgraph/faces/drawing.py)
    with Drawing(args.plot) if args.plot else contextlib.nullcontext() as drawing:
        # one query: the kernels it may run loaded here first (compiled, on a first run after an install), so
        # its budget never holds a compile; no warm-up thread, which would load more and compete with the query
        # for the interpreter (planners/warmup.py)
        lib = Library.open(args.library, writable=args.learn, warm=False)
        warm_kernels(lib.planner)
        plan = targets.plan(lib, scene, scene_file=args.scene, learn=args.learn, **fields)
        for line in targets.notes(plan):  # with --request: what it gives that is not used, warnings
            sys.stderr.write(f"pathgraph: {line}\n")
        if not plan.ok:
            raise InfeasibleError(f"no plan: {plan.reason}")
        if drawing is not None:
            drawing.send(plan_figure(plan, lib.robot))
        if args.out:
            plan.write_json(args.out)
        if args.csv:
            plan.to_csv(args.csv)
        _write_exports(args, plan, lib, scene)
        if drawing is not None:
            drawing.wait()
    at_speed = plural(plan.info.get("switches_at_speed", 0), "switch", "switches")
    print(
        f"{plan.method} plan: {plan.duration:.4f} s, {plural(len(plan.pieces), 'piece')} "
        f"({at_speed} at speed, {plural(plan.info.get('stops', 0), 'stop')}), "
        f"{plural(len(plan.trajectory.t), 'point')} every {plan.dt:g} s, certificate "
        f"{'passed' if plan.certificate.passed else 'FAILED'}; planned in {plan.timings['total'] * 1e3:.1f} ms"
    )
    if args.learn and plan.info.get("learned"):
        print(
            f"learned {plural(plan.info['learned'], 'primitive')}: {args.library} holds {len(lib.primitives)}, "
            f"{lib.learned} learned"
        )
    elif args.learn:
        print(f"learned nothing: {plan.info.get('learn')}")
    for path in (args.out, args.csv, args.plot, args.html, args.ros2, args.bag):
        if path:
            print(f"wrote {path}")
    return EXIT_OK


def _check_exports(args) -> None:
    """The extras and output paths of ``plan --html / --ros2 / --bag``, checked before planning."""
    if args.html:
        require_extra("view", "pathgraph plan --html")
    if args.bag:
        require_extra("ros2", "pathgraph plan --bag")
        if os.path.lexists(args.bag):
            raise PathgraphError(f"--bag {args.bag} exists (a bag is written to a new folder)")
    for flag, out in (("--html", args.html), ("--ros2", args.ros2), ("--bag", args.bag)):
        _output_file(flag, out)


def _write_exports(args, plan, lib, scene) -> None:
    """The plan's 3-D view (``--html``), ROS 2 JointTrajectory YAML (``--ros2``) and rosbag2 (``--bag``)."""
    if args.html:
        lib.view(plan, scene, args.html)
    if args.ros2 or args.bag:
        from pathgraph.plans import ros2

        frame = ros2.base_frame(lib.robot)
        if args.ros2:
            ros2.write_yaml(plan, args.ros2, frame)
        if args.bag:
            ros2.write_bag(plan, args.bag, frame)


def _view(args) -> int:
    require_extra("view", "pathgraph view")
    from pathgraph.faces.facade import library_robot
    from pathgraph.faces.view import view_plan
    from pathgraph.geometry.scene import Scene
    from pathgraph.library.data import stored_params
    from pathgraph.plans.plan import read_plan

    _output_file("--out", args.out)
    params = stored_params(args.library)
    doc = read_plan(args.plan, params.get("joint_names"))  # not a plan, another robot's: before the robot is made
    scene = None if args.scene is None else Scene.of(args.scene)
    view = view_plan(library_robot(params), doc, scene, args.out)
    print(f"wrote {view.path} ({len(view.html.encode()) / 1e6:.1f} MB)")
    return EXIT_OK


def _serve(args) -> int:
    require_extra("service", "pathgraph serve")
    if os.path.isfile(args.library):  # the planning processes' forkserver opens it while the web stack imports
        from pathgraph.faces.pool import start_preload

        start_preload(os.path.abspath(args.library), writable=args.learn)
    from pathgraph.faces.service import serve  # which checks --host and --port (0: any free port)

    serve(
        args.library,
        host=args.host,
        port=args.port,
        learn=args.learn,
        token_file=args.token_file,
        insecure=args.insecure,
        threads=args.threads,
        queue=args.queue,
    )
    return EXIT_OK


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(
        prog="pathgraph",
        description="Kinodynamic path switching for robot manipulators.",
        epilog="exit codes: 0 success, 1 internal error, 2 bad input (or a missing extra), 3 no feasible motion, "
        "4 serve cannot listen on --host/--port (e.g. the port is in use), 130 interrupted",
    )
    parser.add_argument("--version", action="version", version=f"pathgraph {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)
    demo = sub.add_parser("demo", help="phase-plane figure of a Panda reach-avoid set and its profiles")
    demo.add_argument("--out", default="pathgraph-demo.png", help="PNG to write (default: %(default)s)")
    demo.add_argument("--n-grid", type=int, default=400, help="grid intervals (default: %(default)s)")
    demo.set_defaults(func=_demo)
    paper = sub.add_parser("paper-example", help="reproduce §4 of the paper: switch, I_A, I_B, I*, Figs. 1-4")
    paper.add_argument("--out-dir", default="paper-figures", help="folder for the four PNGs (default: %(default)s)")
    paper.add_argument("--n-grid", type=int, default=1000, help="grid intervals (default: %(default)s)")
    paper.set_defaults(func=_paper_example)
    build = sub.add_parser("build", help="build (or resume) a primitive library")
    build.add_argument("--robot", required=True, help="example-robot-data name (panda, ur5) or a URDF path")
    build.add_argument("--srdf", help="SRDF with the disabled collision pairs (with a URDF)")
    build.add_argument(
        "--joint-limits",
        metavar="FILE",
        help="MoveIt joint_limits.yaml overriding the robot's limits per joint (e.g. "
        "pathgraph/data/franka_joint_limits.yaml for a Panda URDF); stored in the library",
    )
    build.add_argument(
        "--scene",
        action="append",
        metavar="FILE",
        help="scene (MoveIt YAML or pathgraph JSON/YAML); colliding primitives are dropped. Given "
        "several times: instances of a workcell (primitives free in at least one are kept)",
    )
    build.add_argument(
        "--tasks",
        action="append",
        metavar="FILE",
        help="example queries of the workcell: a MoveIt MotionPlanRequest YAML, or a JSON/YAML list "
        "of {start, goal} (joints or end-effector poses); may be given several times",
    )
    build.add_argument("--primitives", type=int, default=2000, help="number of primitives (default: %(default)s)")
    build.add_argument("--out", required=True, help="library file to write (SQLite)")
    build.add_argument("--seed", type=int, default=0, help="random seed (default: %(default)s)")
    build.add_argument("--n-grid", type=int, default=100, help="grid intervals per primitive (default: %(default)s)")
    build.add_argument(
        "--resolution", type=float, default=0.02, help="collision-check resolution in rad (default: %(default)s)"
    )
    where = build.add_mutually_exclusive_group()
    where.add_argument("--workers", type=int, help="local worker processes (default: 1)")
    where.add_argument("--scheduler", help="address of a Dask scheduler, e.g. tcp://127.0.0.1:8786")
    build.set_defaults(func=_build)
    info = sub.add_parser("info", help="describe a library file")
    info.add_argument("file")
    info.add_argument("--json", action="store_true", help="print JSON")
    info.add_argument(
        "--verify",
        action="store_true",
        help="recompute the digest from the contents and compare it with the stored one (exit 2 if they differ)",
    )
    info.set_defaults(func=_info)
    index = sub.add_parser("index", help="add (or complete) a library file's swept-volume scene index")
    index.add_argument("file")
    index.add_argument("--voxel", type=float, default=0.05, help="outer voxel edge in m (default: %(default)s)")
    index.add_argument("--inner-voxel", type=float, default=0.02, help="inner voxel edge in m (default: %(default)s)")
    index.set_defaults(func=_index)
    plan = sub.add_parser(
        "plan",
        help="plan a certified motion from --start to --goal on a library",
        description="Plan a certified motion from --start to --goal (or --goal-pose), or for a MoveIt "
        "--request, on a library and print its summary. Joint lists may start with a minus: --start "
        "-0.3,-0.785,0,-2.356,0,1.571,0.785 (the same as --start=-0.3,...; --goal-pose too).",
    )
    plan.add_argument("--library", required=True, help="library file (SQLite)")
    plan.add_argument(
        "--start",
        help="start joint positions q1,...,qn (rad), e.g. -0.3,-0.785,... or [-0.3, -0.785, ...], or a named "
        "state of the robot's SRDF (ready); with --request: replaces the request's start",
    )
    plan.add_argument("--goal", help="goal joint positions q1,...,qn (rad), or a named state (ready)")
    plan.add_argument(
        "--goal-pose",
        metavar="X,Y,Z,QX,QY,QZ,QW",
        help="goal pose of the end-effector frame (pathgraph info prints it; --frame another) in the robot's "
        "root frame: position in m, quaternion [x, y, z, w]",
    )
    plan.add_argument("--frame", help="the frame of the robot --goal-pose places (any frame of the model)")
    plan.add_argument(
        "--request",
        metavar="FILE",
        help="a MoveIt MotionPlanRequest YAML: start, goal (joints or a pose), budget (allowed_planning_time, "
        "unless --timeout), scaling factors; what it gives that is not used is listed on stderr",
    )
    plan.add_argument("--scene", help="obstacles (MoveIt YAML or pathgraph JSON/YAML)")
    plan.add_argument(
        "--out",
        help="plan JSON to write (ROS JointTrajectory field names); without it no JSON "
        "is written (the summary is printed either way)",
    )
    plan.add_argument("--plot", help="PNG of the phase plane along the route and q, q̇, τ against time")
    plan.add_argument("--csv", help="CSV of the sampled trajectory")
    plan.add_argument("--html", help="the plan's 3-D view: one self-contained HTML page (pathgraph view)")
    plan.add_argument("--ros2", metavar="YAML", help="the plan as a ROS 2 trajectory_msgs/msg/JointTrajectory (YAML)")
    plan.add_argument("--bag", metavar="DIR", help="a rosbag2 (sqlite3) in the new folder DIR, on /joint_trajectory")
    plan.add_argument("--dt", type=float, default=0.01, help="sample period in s (default: %(default)s)")
    plan.add_argument(
        "--profile",
        choices=("time-optimal", "jerk-limited"),
        help="velocity profile (default: jerk-limited where the robot has jerk limits)",
    )
    plan.add_argument(
        "--timeout",
        type=float,
        metavar="SECONDS",
        help="wall-clock budget of the whole query, fallback included (default: 5, or the request's "
        "allowed_planning_time)",
    )
    plan.add_argument(
        "--learn",
        action="store_true",
        help="add the path of a fallback answer to the library file (opened for writing)",
    )
    plan.set_defaults(func=_plan)
    view = sub.add_parser("view", help="a plan's 3-D view: one self-contained HTML page (opens offline)")
    view.add_argument("plan", help="plan JSON (pathgraph plan --out)")
    view.add_argument("--library", required=True, help="the library the plan was made on (its robot is drawn)")
    view.add_argument("--scene", help="obstacles (MoveIt YAML or pathgraph JSON/YAML)")
    view.add_argument("--out", required=True, help="HTML file to write")
    view.set_defaults(func=_view)
    serve = sub.add_parser("serve", help="serve a library over HTTP (FastAPI; OpenAPI at /docs)")
    serve.add_argument("--library", required=True, help="library file (SQLite)")
    serve.add_argument("--host", default="127.0.0.1", help="address to bind (default: %(default)s)")
    serve.add_argument(
        "--port", type=int, default=8000, help="port, 0 for any free port (the log says which; default: %(default)s)"
    )
    serve.add_argument(
        "--token-file",
        metavar="FILE",
        help="bearer tokens, one per line (else PATHGRAPH_TOKEN): required by every endpoint but GET /health",
    )
    serve.add_argument(
        "--threads",
        type=int,
        default=2,
        help="planning processes, a fixed pool; each opens the library and plans one request at a "
        "time (default: %(default)s)",
    )
    serve.add_argument(
        "--queue",
        type=int,
        default=8,
        help="requests that may wait for a planning process; past them 503 (default: %(default)s)",
    )
    serve.add_argument(
        "--insecure", action="store_true", help="serve on a non-loopback address without a token (refused otherwise)"
    )
    serve.add_argument(
        "--learn",
        action="store_true",
        help="add the paths of fallback answers to the library file (opened for writing)",
    )
    serve.set_defaults(func=_serve)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Run one ``pathgraph`` command (``argv``, default the process's arguments); its exit code."""
    return _main(argv)[0]


#: Commands after which the ``pathgraph`` program ends without the interpreter's teardown (:func:`run`).
_QUICK_EXIT = ("plan", "info", "view")


def run() -> None:
    """The ``pathgraph`` program (``python -m pathgraph``, the console script): :func:`main`, then, after the
    commands of ``_QUICK_EXIT`` (and ``plan`` without ``--learn``), the process ends as soon as its output
    is out — its exit handlers run and its streams flushed, as at any exit — without the interpreter's
    teardown of every module and object (numba's and LLVM's, pinocchio's models: ~0.4 s of a 2 s command;
    multiprocessing's children end the same way, ``os._exit``). Every file a command writes is closed and
    renamed into place before it returns."""
    code, args = _main(None)
    quick = args is not None and args.command in _QUICK_EXIT and not getattr(args, "learn", False)
    if not quick:
        sys.exit(code)
    _quick_exit(code)


def _quick_exit(code: int) -> None:
    import atexit
    import threading

    shutdown = getattr(threading, "_shutdown", None)
    run_exit_handlers = getattr(atexit, "_run_exitfuncs", None)
    if shutdown is None or run_exit_handlers is None:  # not CPython: the ordinary exit
        sys.exit(code)
    try:
        shutdown()  # as the interpreter's exit: threading's exit hooks (thread pools), non-daemon threads joined
        run_exit_handlers()
    finally:
        for stream in (sys.stdout, sys.stderr):
            try:
                stream.flush()
            except (OSError, ValueError):  # a reader that quit (head), a closed stream
                pass
    os._exit(code)


def _main(argv: list[str] | None) -> tuple[int, argparse.Namespace | None]:
    args = build_parser().parse_args(number_list_argv(sys.argv[1:] if argv is None else list(argv)))
    return _run_command(args), args


def _run_command(args) -> int:
    try:
        return args.func(args)
    except InfeasibleError as exc:
        sys.stderr.write(f"pathgraph: {exc}\n")
        return EXIT_INFEASIBLE
    except BindError as exc:
        sys.stderr.write(f"pathgraph: {exc}\n")
        return EXIT_ADDRESS
    except MissingExtraError as exc:  # "pathgraph serve needs the service extra: pip install ..."
        sys.stderr.write(f"{exc}\n")
        return EXIT_INPUT
    except PathgraphError as exc:
        sys.stderr.write(f"pathgraph: {exc}\n")
        return EXIT_INPUT
    except BrokenPipeError:  # output piped into a reader that quit (e.g. head)
        return EXIT_OK
    except KeyboardInterrupt:
        sys.stderr.write("pathgraph: interrupted\n")
        return 130
    except Exception as exc:  # never a traceback on the command line
        sys.stderr.write(f"pathgraph: internal error: {type(exc).__name__}: {exc}\n")
        return EXIT_INTERNAL


if __name__ == "__main__":
    run()
