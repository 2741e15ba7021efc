"""A plan in 3-D: one self-contained HTML page (``pathgraph view``, ``plan --html``, ``Library.view``).

The page is meshcat's static viewer — meshcat's ``main.min.js`` (three.js, its loaders and orbit controls,
853 kB, from the ``meshcat`` distribution of the ``[view]`` extra) inlined, with the scene as meshcat's own
msgpack commands — so it opens offline from the file, with no server and nothing fetched. It shows

* the robot, drawn from its URDF's ``<visual>`` meshes as pathgraph reads them
  (:func:`pathgraph.geometry.meshes.urdf_visuals`, :func:`~pathgraph.geometry.meshes.read_mesh`), or from its
  collision geometry where it has no readable visual meshes;
* the scene's obstacles (boxes, cylinders, spheres);
* the motion at real time, playing on load, with play/pause and a time slider; ``page.html#t=1.5`` opens
  paused at 1.5 s. Link poses are pinocchio's forward kinematics of the plan's samples, interpolated to
  :data:`FPS` frames per second;
* the end effector's trace, coloured by piece, with the switches between pieces marked (at speed, stop);
* the certificate's summary (worst limit ratios, minimum clearance) and a toggle for the collision geometry
  the certificate checked (:func:`pathgraph.plans.verify.verifier_robot`: the files' geometry read on the
  verifier's own path).

meshcat and its msgpack are imported when a page is made (``require_extra("view", ...)``); the rest of this
module needs only the core.
"""

from __future__ import annotations

import base64
import html
import json
import os
from dataclasses import dataclass, replace

import numpy as np
import pinocchio as pin

from pathgraph import _validate
from pathgraph._extras import require_extra
from pathgraph._files import atomic_write
from pathgraph._text import plural
from pathgraph.errors import PathgraphError
from pathgraph.geometry.meshes import geometry_shape, read_mesh, urdf_visuals
from pathgraph.geometry.scene import Scene
from pathgraph.plans.plan import read_plan
from pathgraph.plans.verify import verifier_robot

__all__ = ["FPS", "PlanView", "view_plan", "certificate_summary"]

#: Frames per second of the page's motion (link poses computed per frame).
FPS = 30
_BODY, _COLLISION, _OBSTACLE = 0xD9D9DE, 0xFF8C1A, 0x8FA3BF
_PIECES = (0x1F77B4, 0x9467BD, 0x17BECF, 0xE377C2, 0x2CA02C, 0xBCBD22)  # trace colour per piece, cycled
_MARKS = {"start": 0xFFFFFF, "goal": 0xFFD700, "at-speed": 0x2ECC40, "stop": 0xFF4136, "continue": 0xAAAAAA}
_LIMITS = ("torque", "velocity", "acceleration", "jerk")


@dataclass(frozen=True)
class PlanView:
    """The 3-D view of a plan: ``html`` (one self-contained page), shown inline in a notebook
    (``_repr_html_``); ``path``: the file it was written to, if any."""

    html: str
    path: str | None = None

    def write(self, path: str | os.PathLike) -> "PlanView":
        """Write the page to ``path`` atomically; the view with its ``path``."""
        atomic_write(path, self.html)
        return replace(self, path=os.fspath(path))

    def _repr_html_(self) -> str:
        doc = html.escape(self.html, quote=True)
        return f'<iframe srcdoc="{doc}" style="width: 100%; height: 520px; border: none"></iframe>'

    def __repr__(self) -> str:
        where = f", {self.path}" if self.path else ""
        return f"PlanView({len(self.html.encode()) / 1e6:.1f} MB{where})"


@dataclass(frozen=True)
class _Part:
    """One piece of geometry moving with pinocchio joint ``joint``, at ``placement`` (4x4) in its frame."""

    joint: int
    placement: np.ndarray
    kind: str  # "mesh", "box", "sphere", "cylinder" or "capsule"
    shape: object  # mesh: triangles (m, 3, 3); else the URDF's dims


def _visual_parts(robot) -> tuple[list[_Part], str]:
    """The robot's ``<visual>`` geometry, or (where it has none pathgraph can read) its collision geometry."""
    src = robot.collision_sources
    model = robot.model
    if src is not None:
        try:
            parts = []
            for e in urdf_visuals(src.urdf, src.package_dirs):
                if not model.existFrame(e.link, pin.FrameType.BODY):
                    continue
                frame = model.frames[model.getFrameId(e.link, pin.FrameType.BODY)]
                shape = read_mesh(e.file, e.link).coordinates(e.scale) if e.kind == "mesh" else e.dims
                parts.append(_Part(int(frame.parentJoint), frame.placement.homogeneous @ e.origin, e.kind, shape))
            if parts:
                return parts, f"its URDF's visual meshes ({_triangles(parts):,} triangles)"
        except (PathgraphError, ImportError) as exc:  # a visual mesh pathgraph cannot read: the collision one
            return _collision_parts(robot), f"its collision geometry (visual meshes not read: {exc})"
    parts = _collision_parts(robot)
    return parts, "its collision geometry" if parts else "its joints (it has no geometry)"


def _collision_parts(robot) -> list[_Part]:
    """The collision geometry the certificate checks (verify.verifier_robot's model), part by part."""
    gm = verifier_robot(robot).collision_model
    parts = []
    for go in () if gm is None else gm.geometryObjects:
        shape = geometry_shape(go.geometry)
        if shape is not None:
            parts.append(_Part(int(go.parentJoint), np.asarray(go.placement.homogeneous), *shape))
    return parts


def _triangles(parts) -> int:
    return sum(p.shape.shape[0] for p in parts if p.kind == "mesh")


def _skeleton(robot) -> list[_Part]:
    """Balls at the joints and rods to each child joint: how a robot without geometry is drawn."""
    model, parts = robot.model, []
    ee = model.frames[robot.ee_frame_id]
    for j in range(1, model.njoints):
        parts.append(_Part(j, np.eye(4), "sphere", (0.02,)))
        ends = [model.jointPlacements[c].translation for c in range(j + 1, model.njoints) if model.parents[c] == j]
        for offset in ends + ([ee.placement.translation] if ee.parentJoint == j else []):
            length = float(np.linalg.norm(offset))
            if length > 1e-6:
                parts.append(_Part(j, _along(offset / length, offset / 2), "cylinder", (0.01, length)))
    return parts


def _along(axis: np.ndarray, centre: np.ndarray) -> np.ndarray:
    """A placement whose z axis is ``axis``, at ``centre``."""
    T = np.eye(4)
    T[:3, :3] = pin.Quaternion.FromTwoVectors(np.array([0.0, 0.0, 1.0]), axis).matrix()
    T[:3, 3] = centre
    return T


def certificate_summary(certificate: dict | None) -> list[str]:
    """The certificate of a plan's JSON in a few lines: passed or not, the worst ratio of each limit, the
    minimum clearance and the collision guarantee, the geometry checked."""
    if not certificate:
        return ["no certificate"]
    lines = ["certificate " + ("passed" if certificate.get("passed") else f"FAILED: {certificate.get('reason')}")]
    checks = certificate.get("checks")
    checks = {k: v for k, v in checks.items() if isinstance(v, dict)} if isinstance(checks, dict) else {}
    values = {k: checks.get(f"{k}_limits", {}).get("value") for k in _LIMITS}
    ratios = [f"{k} {v:.3f}" for k, v in values.items() if isinstance(v, (int, float))]
    if ratios:
        lines.append("worst limit ratios: " + ", ".join(ratios) + " (1 = at the limit)")
    clearance = certificate.get("min_clearance")
    guarantee = certificate.get("collision_guarantee")
    if isinstance(clearance, (int, float)):
        lines.append(f"minimum clearance proven: {1e3 * clearance:.1f} mm ({guarantee or 'checked'})")
    elif guarantee:
        lines.append(f"collision-free ({guarantee}; no clearance figure)")
    else:
        lines.append("collisions not checked")
    geometry = certificate.get("collision_geometry")
    if geometry:
        lines.append(f"collision geometry {geometry.get('digest')} ({geometry.get('reader')})")
    return lines


# --------------------------------------------------------------------------- the page
def view_plan(robot, plan, scene=None, path: str | os.PathLike | None = None) -> PlanView:
    """The 3-D view of ``plan`` (a Plan, its JSON document or a plan file) for ``robot`` in ``scene`` (a
    Scene, a dict, a file or None); written to ``path`` (atomically) if given. An InputError where the plan
    is not one, has no trajectory, or names other joints than the robot's."""
    require_extra("view", "the 3-D view of a plan")
    _validate.robot(robot)
    doc = read_plan(plan, robot.joint_names)
    scene = Scene.of(scene)
    page = PlanView(_page(robot, doc, scene))
    return page if path is None else page.write(path)


def _interpolate(doc: dict, times: np.ndarray) -> np.ndarray:
    """The plan's joint positions at ``times``, linear between its samples."""
    t = np.array([p["time_from_start"] for p in doc["points"]], dtype=float)
    q = np.array([p["positions"] for p in doc["points"]], dtype=float)
    return np.stack([np.interp(times, t, q[:, j]) for j in range(q.shape[1])], axis=1)


def _frames(doc: dict) -> tuple[np.ndarray, np.ndarray]:
    """Frame times (uniform, at most 1/FPS apart, from 0 to the end) and the joint positions there."""
    end = float(doc["points"][-1]["time_from_start"])
    tf = np.linspace(0.0, end, max(2, int(np.ceil(end * FPS)) + 1))
    return tf, _interpolate(doc, tf)


def _poses(robot, Q: np.ndarray, joints: list[int]) -> tuple[np.ndarray, np.ndarray]:
    """Per configuration: each joint's pose (column-major 4x4, float32) and the end effector's position."""
    model, data = robot.model, robot.model.createData()
    poses = np.empty((len(Q), len(joints), 16), dtype=np.float32)
    ee = np.empty((len(Q), 3))
    for k, q in enumerate(Q):
        pin.forwardKinematics(model, data, q)
        pin.updateFramePlacement(model, data, robot.ee_frame_id)
        for i, j in enumerate(joints):
            poses[k, i] = data.oMi[j].homogeneous.T.ravel()
        ee[k] = data.oMf[robot.ee_frame_id].translation
    return poses, ee


def _page(robot, doc: dict, scene: Scene) -> str:
    import meshcat.geometry as mg
    import umsgpack

    body, drawn = _visual_parts(robot)
    collision = _collision_parts(robot)
    if not body:
        body = _skeleton(robot)
    joints = sorted({p.joint for p in body + collision} - {0})
    tf, Q = _frames(doc)
    poses, trace = _poses(robot, Q, joints)
    commands: list[dict] = []

    def put(path: str, obj, matrix=None) -> None:
        commands.append({"type": "set_object", "object": obj.lower(), "path": path})
        if matrix is not None:
            commands.append({"type": "set_transform", "path": path, "matrix": [float(v) for v in matrix.T.ravel()]})

    def objects(kind: str, d, material):
        if kind == "mesh":
            V, inverse = np.unique(np.asarray(d, dtype=np.float32).reshape(-1, 3), axis=0, return_inverse=True)
            return [(mg.Mesh(mg.TriangularMeshGeometry(V, inverse.reshape(-1, 3)), material), np.eye(4))]
        if kind == "box":
            return [(mg.Mesh(mg.Box(list(d)), material), np.eye(4))]
        if kind == "sphere":
            return [(mg.Mesh(mg.Sphere(d[0]), material), np.eye(4))]
        up = np.array([[1.0, 0, 0, 0], [0, 0, -1, 0], [0, 1, 0, 0], [0, 0, 0, 1]])  # three.js's y axis to z
        out = [(mg.Mesh(mg.Cylinder(d[1], d[0]), material), up)]
        if kind == "capsule":
            for z in (-d[1] / 2, d[1] / 2):
                end = np.eye(4)
                end[2, 3] = z
                out.append((mg.Mesh(mg.Sphere(d[0]), material), end))
        return out

    def draw(parts, group: str, material) -> None:
        for k, part in enumerate(parts):
            for m, (obj, local) in enumerate(objects(part.kind, part.shape, material)):
                put(f"/pathgraph/robot/j{part.joint}/{group}/{k}-{m}", obj, part.placement @ local)

    draw(body, "body", mg.MeshPhongMaterial(color=_BODY, shininess=30))
    draw(collision, "collision", mg.MeshLambertMaterial(color=_COLLISION, opacity=0.55))
    for k, obstacle in enumerate(scene):
        material = mg.MeshLambertMaterial(color=_OBSTACLE, opacity=0.85)
        dims = {"box": obstacle.dims, "sphere": obstacle.dims, "cylinder": obstacle.dims[::-1]}[obstacle.kind]
        for m, (obj, local) in enumerate(objects(obstacle.kind, dims, material)):
            put(f"/pathgraph/scene/{k}-{m}", obj, obstacle.transform @ local)
    route = doc.get("route") or []
    starts = np.array([float(r["t_start"]) for r in route[1:]])
    piece = np.searchsorted(starts, tf, side="right")
    colours = np.array([[(c >> 16) / 255, (c >> 8 & 255) / 255, (c & 255) / 255] for c in _PIECES])
    trace_colour = colours[piece % len(_PIECES)].astype(np.float32)
    line = mg.Line(
        mg.PointsGeometry(trace.T.astype(np.float32), trace_colour.T), mg.LineBasicMaterial(vertexColors=True)
    )
    put("/pathgraph/trace", line)
    marks = [("start", 0.0), *((r.get("entry", "continue"), float(r["t_start"])) for r in route[1:])]
    marks.append(("goal", float(tf[-1])))
    _, at = _poses(robot, _interpolate(doc, np.array([tm for _, tm in marks])), [])
    for k, ((kind, _), p) in enumerate(zip(marks, at)):
        T = np.eye(4)
        T[:3, 3] = p
        put(
            f"/pathgraph/marks/{k}",
            mg.Mesh(mg.Sphere(0.018), mg.MeshLambertMaterial(color=_MARKS.get(kind, 0xAAAAAA))),
            T,
        )
    # the camera: from the front right, above, on everything the robot passes and the obstacles
    reach = [poses[:, :, 12:15].reshape(-1, 3), trace, np.zeros((1, 3))]
    reach += [np.array(o.position) + np.array([[-1.0], [1.0]]) * max(o.dims) for o in scene]
    lo, hi = np.min([r.min(axis=0) for r in reach], axis=0), np.max([r.max(axis=0) for r in reach], axis=0)
    centre, radius = (lo + hi) / 2, max(0.5, float(np.linalg.norm(hi - lo)) / 2)
    centre[2] += 0.12 * radius  # the scene a little low in the page: the summary is at its top
    eye = centre + 1.7 * radius * np.array([0.70, 0.55, 0.45])
    data = {
        "duration": float(tf[-1]),
        "frames": int(len(tf)),
        "nodes": [["pathgraph", "robot", f"j{j}"] for j in joints],
        "collision": sorted({f"pathgraph/robot/j{p.joint}/collision" for p in collision}),
        "poses": base64.b64encode(poses.tobytes()).decode(),
        "pieces": [[float(r["t_start"]), float(r["t_end"]), str(r.get("entry"))] for r in route],
        "camera": {"eye": eye.tolist(), "target": centre.tolist()},
        "grid": 0.15 * radius,  # meshcat's 20 m grid scaled to the scene (every line in front of the camera)
        "commands": [base64.b64encode(umsgpack.packb(c)).decode() for c in commands],
    }
    return _html(doc, data, drawn, len(scene), len(collision))


def _html(doc: dict, data: dict, drawn: str, obstacles: int, collision: int) -> str:
    import meshcat

    with open(os.path.join(meshcat.viewer_assets_path(), "dist", "main.min.js"), encoding="utf-8") as f:
        viewer_js = f.read()
    route = doc.get("route") or []
    entries = [r.get("entry") for r in route[1:]]
    at_speed, stops = entries.count("at-speed"), entries.count("stop")
    title = f"{doc.get('method') or ''} plan: {float(doc['points'][-1]['time_from_start']):.4f} s".lstrip()
    if route:
        title += f", {plural(len(route), 'piece')} ({plural(at_speed, 'switch', 'switches')} at speed, "
        title += f"{plural(stops, 'stop')})"
    lines = [
        *certificate_summary(doc.get("certificate")),
        f"robot drawn from {drawn}; {plural(obstacles, 'obstacle')}",
    ]
    info = "".join(f"<div>{html.escape(line)}</div>" for line in lines)
    legend = " ".join(
        f'<span style="color:#{_MARKS[k]:06x}">●</span> {k}' for k in ("start", "at-speed", "stop", "goal")
    )
    toggle = "" if not collision else '<label><input id="collision" type="checkbox"> collision geometry checked</label>'
    payload = json.dumps(data).replace("</", "<\\/")
    return (
        _PAGE.replace("@TITLE@", html.escape(title))
        .replace("@INFO@", info)
        .replace("@LEGEND@", legend)
        .replace("@TOGGLE@", toggle)
        .replace("@VIEWER@", viewer_js)
        .replace("@DATA@", payload)
    )


_PAGE = """<!DOCTYPE html>
<html>
<head><meta charset="utf-8"><title>@TITLE@</title>
<style>
body { margin: 0; font: 12px/1.3 system-ui, sans-serif; overflow: hidden; }
#meshcat-pane { width: 100vw; height: 100vh; overflow: hidden; }
#info { position: absolute; left: 8px; top: 8px; padding: 5px 8px; max-width: 40em;
        background: rgba(255,255,255,0.85); border-radius: 4px; }
#info b { font-size: 13px; }
#bar { position: absolute; left: 8px; right: 8px; bottom: 8px; display: flex; gap: 10px; align-items: center;
       padding: 5px 9px; background: rgba(255,255,255,0.85); border-radius: 4px; }
#time { flex: 1; }
#clock { font-variant-numeric: tabular-nums; min-width: 9em; }
</style></head>
<body>
<div id="meshcat-pane"></div>
<div id="info"><b>@TITLE@</b>@INFO@</div>
<div id="bar"><button id="play">pause</button><input id="time" type="range" min="0" step="any" value="0">
<span id="clock"></span><span>trace by piece: @LEGEND@</span>@TOGGLE@</div>
<script>@VIEWER@</script>
<script>
"use strict";
const D = @DATA@;
const viewer = new MeshCat.Viewer(document.getElementById("meshcat-pane"));
function bytes(b64) { const s = atob(b64), a = new Uint8Array(s.length);
  for (let i = 0; i < s.length; i++) a[i] = s.charCodeAt(i); return a; }
for (const c of D.commands) viewer.handle_command_bytearray(bytes(c));
const poses = new Float32Array(bytes(D.poses).buffer);
const yUp = (p) => [p[0], p[2], -p[1]];  // meshcat's camera and its orbit controls live in three.js's y-up frame
viewer.camera.position.set(...yUp(D.camera.eye));
viewer.controls.target.set(...yUp(D.camera.target));
viewer.controls.update();
viewer.set_property(["Grid"], "scale", [D.grid, D.grid, D.grid]);
const slider = document.getElementById("time"), clock = document.getElementById("clock");
const button = document.getElementById("play"), toggle = document.getElementById("collision");
slider.max = D.duration;
let t = 0, playing = true, wall = 0, from = 0;
function show(time) {
  t = Math.min(Math.max(time, 0), D.duration);
  const k = D.frames > 1 ? Math.round(t / D.duration * (D.frames - 1)) : 0, n = D.nodes.length;
  for (let i = 0; i < n; i++) viewer.set_transform(D.nodes[i], poses.subarray((k * n + i) * 16, (k * n + i + 1) * 16));
  let piece = 0;
  while (piece + 1 < D.pieces.length && D.pieces[piece + 1][0] <= t) piece++;
  slider.value = t;
  clock.textContent = t.toFixed(2) + " / " + D.duration.toFixed(2) + " s" +
    (D.pieces.length ? ", piece " + (piece + 1) + " of " + D.pieces.length : "");
  document.body.dataset.t = t.toFixed(4);
  viewer.set_dirty();
}
function play(on) { playing = on; button.textContent = on ? "pause" : "play";
  from = t >= D.duration ? 0 : t; wall = performance.now(); }
function step(now) {
  if (playing) { const s = from + (now - wall) / 1000;   // real time; a second's rest at the goal, then again
    if (s > D.duration + 1) { from = 0; wall = now; show(0); } else show(s); }
  requestAnimationFrame(step);
}
function fromHash() { const m = /(?:^#|&)t=([-+0-9.eE]+)/.exec(location.hash);
  if (m && isFinite(parseFloat(m[1]))) { show(parseFloat(m[1])); play(false); return true; } return false; }
button.onclick = () => play(!playing);
slider.oninput = () => { show(parseFloat(slider.value)); play(false); };
function collision(on) { for (const p of D.collision) viewer.set_property(p.split("/"), "visible", on);
  viewer.set_dirty(); }
if (toggle) toggle.onchange = () => collision(toggle.checked);
collision(false);
window.addEventListener("hashchange", fromHash);
if (!fromHash()) { show(0); play(true); }
requestAnimationFrame(step);
requestAnimationFrame(() => requestAnimationFrame(() => { document.body.dataset.ready = "1"; }));
</script>
</body>
</html>
"""
