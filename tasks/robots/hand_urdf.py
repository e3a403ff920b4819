"""The floating-wrist URDF of a hand (``resbench.tasks.robots.hand_specs``), derived once from its
source in the installed mani-skill wheel and read by every engine.

The derived URDF differs from the source as follows, and only as follows:

- a root link ``world_mount`` and the six floating-wrist joints (``hand_specs``); the wrist's child is the hand's
  **palm link**, made the root of the hand's tree: the fixed joints between the source root and
  the palm are reversed (origins inverted), so link frames, inertias and geometry are unchanged.
  Allegro: ManiSkill's ``palm`` frame (6.5 cm below ``base_link``, same orientation: fingers
  along +z); Inspire: ``right_hand_hand_base_link`` (fingers along +y);
- Inspire: the hand's own 2-DoF wrist (``right_hand_wrist_pitch_joint``,
  ``right_hand_wrist_yaw_joint``) is welded at 0, redundant with the floating wrist;
- every ``<dynamics>`` / ``<safety_controller>`` is removed (no engine-side joint friction or
  damping, as for the Panda); source ``<limit>`` effort/velocity values are kept, but the
  drives use :class:`HandSpec`'s force limits, and neither engine enforces the velocity limits
  (Inspire's 0.5 rad/s: its fingers close at ≈ 10 rad/s under the drives, both engines);
- links without ``<inertial>`` (the wrist's virtual links, Allegro ``palm``/``wrist``, Inspire
  fingertip frames) get ``VIRTUAL_LINK_MASS`` / ``VIRTUAL_LINK_INERTIA`` (PyBullet would give
  each 1 kg);
- inertia tensors that no rigid body of that mass and geometry can have are replaced (see
  :func:`_realizable`). PyBullet zeroes tensors that violate the triangle inequality (13
  Allegro links: "Bad inertia tensor") while SAPIEN accepts them, so the engines would
  disagree; 3 more Allegro links (``link_3.0``, ``link_4.0``, ``link_8.0``) have a moment
  larger than ``m r_max²`` (``link_4.0``/``8.0``: radius of gyration 11 cm on a 2 cm link).
  The replacement is the solid-box inertia of the link's collision bounding box at the file's
  mass, about the file's centre of mass (mass and COM unchanged). Inspire: none replaced. The
  links replaced are listed in the derived file's header;
- Inspire: ``<mimic>`` tags are kept as in the source (SAPIEN can build them; PyBullet ignores
  them; the controller couples them otherwise). ManiSkill chains the thumb (``IP`` mimics
  ``MCP`` which mimics ``CMC_pitch``); :attr:`HandSpec.mimic` gives every follower as a function
  of an *actuated* joint (the composition, checked against the source at build time);
- meshes are referenced by absolute path; ``.glb`` meshes are converted to ``.obj``
  (:func:`~resbench.tasks.robots.assets.pybullet_readable_mesh`; PyBullet cannot read glTF).
  Both engines use each collision mesh's convex hull.
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np

from resbench.tasks.geometry import axis_rotation
from resbench.tasks.robots.assets import (
    CONVERTER_VERSION,
    PYBULLET_MESH_FORMATS,
    cached_dir,
    content_hash,
    maniskill_robot_file,
    pybullet_readable_mesh,
)
from resbench.tasks.robots.hand_specs import HandSpec, hand_joint_names
from resbench.tasks.sim.base import urdf_movable_joints  # pure URDF parsing; imports no engine

#: Bump when the URDF derivation changes, so that old cache entries are not reused.
HAND_BUILDER_VERSION = "1"
#: Root link of every derived hand URDF (fixed to the world at ``load_urdf``'s ``base_pose``).
WORLD_MOUNT_LINK = "world_mount"
#: Limits of the prismatic wrist joints (m) and of the revolute ones (rad).
WRIST_LINEAR_LIMIT = 1.0
WRIST_ANGULAR_LIMIT = 2.0 * math.pi
#: Mass (kg) and isotropic inertia (kg·m², radius of gyration 1 cm) given to virtual links.
VIRTUAL_LINK_MASS = 1e-4
VIRTUAL_LINK_INERTIA = 1e-8


def _fmt(values) -> str:
    return " ".join(repr(float(v)) for v in values)


def _rpy_to_matrix(rpy) -> np.ndarray:
    """URDF convention: ``R = Rz(yaw) Ry(pitch) Rx(roll)``."""
    r, p, y = rpy
    return axis_rotation(2, y) @ axis_rotation(1, p) @ axis_rotation(0, r)


def _matrix_to_rpy(m: np.ndarray) -> np.ndarray:
    """Inverse of :func:`_rpy_to_matrix` (roll = 0 at the pitch = ±π/2 singularity)."""
    pitch = math.asin(max(-1.0, min(1.0, -m[2, 0])))
    if math.hypot(m[2, 1], m[2, 2]) > 1e-9:
        return np.array([math.atan2(m[2, 1], m[2, 2]), pitch, math.atan2(m[1, 0], m[0, 0])])
    return np.array([0.0, pitch, math.atan2(-m[0, 1], m[1, 1])])


def _origin(elem: ET.Element) -> tuple[np.ndarray, np.ndarray]:
    o = elem.find("origin")
    xyz = (o.get("xyz") if o is not None else None) or "0 0 0"
    rpy = (o.get("rpy") if o is not None else None) or "0 0 0"
    return np.array([float(v) for v in xyz.split()]), np.array([float(v) for v in rpy.split()])


def _set_origin(elem: ET.Element, xyz, rpy) -> None:
    o = elem.find("origin")
    if o is None:
        o = ET.SubElement(elem, "origin")
    o.set("xyz", _fmt(xyz))
    o.set("rpy", _fmt(rpy))


def _add_inertial(link: ET.Element, mass: float, diag, xyz=(0.0, 0.0, 0.0)) -> None:
    inertial = ET.SubElement(link, "inertial")
    ET.SubElement(inertial, "origin", xyz=_fmt(xyz), rpy="0 0 0")
    ET.SubElement(inertial, "mass", value=repr(float(mass)))
    ET.SubElement(inertial, "inertia", ixx=repr(float(diag[0])), ixy="0", ixz="0",
                  iyy=repr(float(diag[1])), iyz="0", izz=repr(float(diag[2])))


def _inertia_tensor(inertial: ET.Element) -> np.ndarray:
    a = inertial.find("inertia").attrib
    g = lambda k: float(a.get(k, "0"))  # noqa: E731
    t = np.array([[g("ixx"), g("ixy"), g("ixz")], [g("ixy"), g("iyy"), g("iyz")],
                  [g("ixz"), g("iyz"), g("izz")]])
    _, rpy = _origin(inertial)
    r = _rpy_to_matrix(rpy)
    return r @ t @ r.T  # in the link frame's axes


def _collision_points(link: ET.Element) -> np.ndarray:
    """(k, 3) points in the link frame whose convex hull is the link's collision geometry
    (box corners, mesh vertices; spheres/cylinders by their bounding boxes)."""
    import trimesh

    pts = []
    for col in link.findall("collision"):
        xyz, rpy = _origin(col)
        geom = col.find("geometry")
        box, mesh = geom.find("box"), geom.find("mesh")
        sphere, cyl = geom.find("sphere"), geom.find("cylinder")
        if box is not None:
            h = np.array([float(v) for v in box.get("size").split()]) / 2
            local = h * np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)])
        elif mesh is not None:
            scale = np.array([float(v) for v in (mesh.get("scale") or "1 1 1").split()])
            local = np.asarray(trimesh.load(mesh.get("filename"), force="mesh", process=False).vertices) * scale
        elif sphere is not None or cyl is not None:
            r = float((sphere if sphere is not None else cyl).get("radius"))
            hz = r if sphere is not None else float(cyl.get("length")) / 2
            local = np.array([[sx * r, sy * r, sz * hz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)])
        else:
            raise ValueError(f"link {link.get('name')!r}: unsupported collision geometry")
        pts.append(local @ _rpy_to_matrix(rpy).T + xyz)
    return np.concatenate(pts) if pts else np.zeros((0, 3))


def _realizable(mass: float, inertia: np.ndarray, com: np.ndarray, points: np.ndarray) -> bool:
    """Whether some rigid body of ``mass`` inside the convex hull of ``points`` (link frame),
    with centre of mass ``com``, can have ``inertia`` (about the COM, link axes).

    Necessary conditions: principal moments ``I_i > 0`` with the triangle inequality
    ``I_i + I_j >= I_k`` (``I_i = ∫ (|r|² - r_i²) dm``), and ``I_k <= m max|r - com|²`` (no mass
    outside the geometry). Links without collision geometry are checked on the first only.
    """
    eig = np.linalg.eigvalsh(0.5 * (inertia + inertia.T))
    if eig[0] <= 0 or eig[0] + eig[1] < eig[2] * (1 - 1e-9):
        return False
    if len(points) == 0:
        return True
    r_max = float(np.max(np.linalg.norm(points - com, axis=1)))
    return eig[2] <= mass * r_max**2 * (1 + 1e-9)


def _fix_inertials(robot: ET.Element) -> tuple[list[str], list[str]]:
    """Give inertia-less links the virtual mass; replace unrealizable tensors by the solid box
    of the collision bounding box (mass and COM kept). Returns ``(virtual, replaced)`` names."""
    virtual, replaced = [], []
    for link in robot.findall("link"):
        inertial = link.find("inertial")
        if inertial is None:
            if link.find("collision") is not None:
                raise RuntimeError(f"link {link.get('name')!r} has collision shapes but no "
                                   "<inertial>; give it a real mass in the builder")
            _add_inertial(link, VIRTUAL_LINK_MASS, [VIRTUAL_LINK_INERTIA] * 3)
            virtual.append(link.get("name"))
            continue
        mass = float(inertial.find("mass").get("value"))
        if not mass > 0:
            raise RuntimeError(f"link {link.get('name')!r} has mass {mass}; engines need > 0")
        com, _ = _origin(inertial)
        points = _collision_points(link)
        if _realizable(mass, _inertia_tensor(inertial), com, points):
            continue
        if len(points) == 0:
            raise RuntimeError(f"link {link.get('name')!r}: invalid inertia and no collision "
                               "geometry to derive one from")
        ext = points.max(axis=0) - points.min(axis=0)
        diag = mass / 12.0 * np.array([ext[1]**2 + ext[2]**2, ext[0]**2 + ext[2]**2,
                                       ext[0]**2 + ext[1]**2])
        link.remove(inertial)
        _add_inertial(link, mass, diag, com)
        replaced.append(link.get("name"))
    return virtual, replaced


def _reroot(robot: ET.Element, new_root: str) -> list[str]:
    """Make ``new_root`` the root of the URDF tree by reversing the (fixed) joints on the path
    from the current root: parent and child swapped, origin inverted. Returns their names."""
    parent_joint = {j.find("child").get("link"): j for j in robot.findall("joint")}
    reversed_names = []
    link = new_root
    path = []
    while link in parent_joint:
        joint = parent_joint[link]
        path.append(joint)
        link = joint.find("parent").get("link")
    for joint in path:
        if joint.get("type") != "fixed":
            raise RuntimeError(f"cannot re-root at {new_root!r}: joint {joint.get('name')!r} on "
                               "the path from the source root is not fixed")
        parent, child = joint.find("parent"), joint.find("child")
        p_name, c_name = parent.get("link"), child.get("link")
        parent.set("link", c_name)
        child.set("link", p_name)
        xyz, rpy = _origin(joint)
        r_inv = _rpy_to_matrix(rpy).T
        _set_origin(joint, -r_inv @ xyz, _matrix_to_rpy(r_inv))
        reversed_names.append(joint.get("name"))
    return reversed_names


def _source_mimic(robot: ET.Element) -> dict[str, tuple[str, float, float]]:
    """The source's mimic tags, chains resolved to a non-mimic leader."""
    tags = {}
    for j in robot.findall("joint"):
        m = j.find("mimic")
        if m is not None:
            tags[j.get("name")] = (m.get("joint"), float(m.get("multiplier", "1")),
                                   float(m.get("offset", "0")))
    resolved = {}
    for follower, (leader, mult, off) in tags.items():
        seen = {follower}
        while leader in tags:
            if leader in seen:
                raise RuntimeError(f"cyclic <mimic> chain through {leader!r}")
            seen.add(leader)
            up, m2, o2 = tags[leader]
            leader, mult, off = up, mult * m2, mult * o2 + off  # q_f = m (m2 q + o2) + o
        resolved[follower] = (leader, mult, off)
    return resolved


def _check_source(spec: HandSpec, robot: ET.Element, source: Path) -> None:
    """Fail loudly if the source URDF no longer matches the spec (e.g. a new mani-skill)."""
    hint = f"{source} does not match HandSpec {spec.name!r}: "
    links = {link.get("name") for link in robot.findall("link")}
    for name in (spec.palm_link, *spec.fingertip_links):
        if name not in links:
            raise RuntimeError(hint + f"no link {name!r}; update resbench.tasks.robots.hand_specs")
    movable = [j.get("name") for j in robot.findall("joint")
               if j.get("type") not in ("fixed", "floating")]
    fingers = [j for j in movable if j not in spec.frozen_joints]
    if fingers != list(spec.all_finger_joints) or not set(spec.frozen_joints) <= set(movable):
        raise RuntimeError(hint + f"movable joints {movable}, expected {list(spec.all_finger_joints)} "
                           f"plus frozen {list(spec.frozen_joints)}")
    mimic = _source_mimic(robot)
    want = {f: (lead, m, o) for f, lead, m, o in spec.mimic}
    if set(mimic) != set(want) or any(
            mimic[f][0] != want[f][0] or not np.allclose(mimic[f][1:], want[f][1:], atol=1e-9)
            for f in want):
        raise RuntimeError(hint + f"resolved <mimic> tags {mimic}, spec has {want}")


def _wrist_chain(robot: ET.Element, palm: str, names: tuple[str, ...]) -> None:
    """Insert ``world_mount`` and the 6 wrist joints ``names`` (x, y, z, roll, pitch, yaw) with
    their virtual links at the top of ``robot``; the last one's child is ``palm``."""
    elems = []
    mount = ET.Element("link", name=WORLD_MOUNT_LINK)
    _add_inertial(mount, VIRTUAL_LINK_MASS, [VIRTUAL_LINK_INERTIA] * 3)
    elems.append(mount)
    parent = WORLD_MOUNT_LINK
    axes = ["1 0 0", "0 1 0", "0 0 1"] * 2
    for i, name in enumerate(names):
        child = palm if i == 5 else f"{name}_link"
        if i < 5:
            link = ET.Element("link", name=child)
            _add_inertial(link, VIRTUAL_LINK_MASS, [VIRTUAL_LINK_INERTIA] * 3)
            elems.append(link)
        prismatic = i < 3
        joint = ET.Element("joint", name=name, type="prismatic" if prismatic else "revolute")
        ET.SubElement(joint, "origin", xyz="0 0 0", rpy="0 0 0")
        ET.SubElement(joint, "parent", link=parent)
        ET.SubElement(joint, "child", link=child)
        ET.SubElement(joint, "axis", xyz=axes[i])
        lim = WRIST_LINEAR_LIMIT if prismatic else WRIST_ANGULAR_LIMIT
        ET.SubElement(joint, "limit", lower=repr(-lim), upper=repr(lim), effort="1000",
                      velocity="100")
        elems.append(joint)
        parent = child
    for k, e in enumerate(elems):
        robot.insert(k, e)


def _resolved_meshes(source: Path, robot: ET.Element) -> dict[str, Path]:
    """Source mesh filename -> absolute path of a file both engines read (.glb -> cached .obj)."""
    out = {}
    for mesh in robot.iter("mesh"):
        name = mesh.get("filename")
        if name in out:
            continue
        if name.startswith("package://") or name.startswith("file://"):
            raise RuntimeError(f"{source}: mesh URI {name!r} is not a plain path")
        path = (source.parent / name).resolve()
        out[name] = path if path.suffix.lower() in PYBULLET_MESH_FORMATS else pybullet_readable_mesh(path)
    return out


def _derive_urdf(spec: HandSpec, source: Path, meshes: dict[str, Path]) -> str:
    tree = ET.parse(str(source))
    robot = tree.getroot()
    _check_source(spec, robot, source)
    robot.set("name", f"resbench_{spec.name}_floating")
    for mesh in robot.iter("mesh"):
        mesh.set("filename", str(meshes[mesh.get("filename")]))
    for joint in robot.findall("joint"):
        for tag in ("dynamics", "safety_controller"):
            for e in joint.findall(tag):
                joint.remove(e)
        if joint.get("name") in spec.frozen_joints:
            joint.set("type", "fixed")
            for tag in ("axis", "limit", "mimic"):
                for e in joint.findall(tag):
                    joint.remove(e)
    reversed_joints = _reroot(robot, spec.palm_link)
    virtual, replaced = _fix_inertials(robot)
    _wrist_chain(robot, spec.palm_link, spec.wrist_joints)
    ET.indent(tree, space="  ")
    header = (
        f"<!-- Derived by resbench.tasks.robots.hand_urdf.hand_urdf (builder {HAND_BUILDER_VERSION}) "
        f"from mani_skill/assets/robots/{spec.source_urdf}; do not edit.\n"
        f"     floating wrist: {', '.join(spec.wrist_joints)} ({WORLD_MOUNT_LINK} -> {spec.palm_link})\n"
        f"     welded at 0: {', '.join(spec.frozen_joints) or 'none'}\n"
        f"     reversed (re-rooted at the palm): {', '.join(reversed_joints) or 'none'}\n"
        f"     virtual mass {VIRTUAL_LINK_MASS} kg: {', '.join(virtual)}\n"
        f"     inertia replaced (unrealizable in the source): {', '.join(replaced) or 'none'} -->\n")
    return '<?xml version="1.0"?>\n' + header + ET.tostring(robot, encoding="unicode") + "\n"


def hand_urdf(spec: HandSpec) -> Path:
    """Path of the derived floating-wrist URDF of ``spec`` (module docstring), built on first
    use under ``<cache>/assets/hand-<name>-<hash>/<name>.urdf``.

    The hash covers the builder version, the mesh converter version, the spec fields the
    derivation reads, the source URDF's bytes and every referenced mesh's absolute path and
    bytes; gains do not enter it. Load with ``fixed_base=True``.
    """
    source = maniskill_robot_file(spec.source_urdf)
    meshes = _resolved_meshes(source, ET.parse(str(source)).getroot())
    digest: list[bytes | str] = [
        HAND_BUILDER_VERSION, CONVERTER_VERSION,
        repr((spec.name, spec.palm_link, spec.fingertip_links, spec.all_finger_joints,
              spec.frozen_joints, spec.mimic, spec.wrist_joints)),
        source.read_bytes()]
    for name in sorted(meshes):
        digest += [name, str(meshes[name]), meshes[name].read_bytes()]
    key = f"hand-{spec.name}-" + content_hash(*digest)

    def build(tmp: Path) -> None:
        text = _derive_urdf(spec, source, meshes)
        out = tmp / f"{spec.name}.urdf"
        out.write_text(text)
        # the file must describe exactly the joints the spec promises
        got = urdf_movable_joints(out)
        if got != hand_joint_names(spec):
            raise RuntimeError(f"derived {spec.name} URDF has movable joints {got}, expected "
                               f"{hand_joint_names(spec)}")

    return cached_dir(key, build) / f"{spec.name}.urdf"


def hand_mass(spec: HandSpec) -> float:
    """Moving mass of :func:`hand_urdf` ``(spec)``: every link but ``world_mount``, kg (the
    gravity load of ``wrist_z`` is this less the two virtual links before it, 0.2 g)."""
    root = ET.parse(str(hand_urdf(spec))).getroot()
    return float(sum(float(link.find("inertial/mass").get("value")) for link in root.findall("link")
                     if link.get("name") != WORLD_MOUNT_LINK))
