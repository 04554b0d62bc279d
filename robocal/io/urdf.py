"""URDF in and out: the serial chain of a URDF as a robot on the chain kernel, and back.

Import (`robot_from_urdf`, `read_urdf`). A URDF joint is six constant elementary motions
(its `<origin xyz rpy>`, Trans(x, y, z)·Rz(yaw)·Ry(pitch)·Rx(roll)) and one joint motion about
or along its `<axis>` — the kernel's own form (robocal.models.urdf), so the robot is the file,
translated: no fit, no conversion. Its parameters are the joint-origin terms of every joint on
the chain, fixed joints included (`origin[<joint>].x` … `.roll`, mm and rad), plus the base frame
(world → root link) and the tool frame (TCP link → TCP) of every robot, both identity on import.
The chain runs from the root link to the TCP link: by default the last link of the unbranched
chain from the root; links off that chain (a gripper's fingers, sensors) are left out, with a
warning. Continuous joints get limits of ±2π. Only what robocal can calibrate is accepted on the
chain: revolute, continuous, prismatic and fixed joints, no mimic joints.

Export. `calibrated_urdf(robot, source)` rewrites, in the user's own URDF text, the origin values
that the robot changed and nothing else: the edit is made in place on the text, so links,
inertias, visuals, collisions, unknown tags and attributes, comments, namespaces and layout stay
byte for byte. `urdf_from_robot(robot)` writes a fresh kinematic URDF of any robot (DH, MDH,
MCPC, URDF): one link per joint frame.

Units: a URDF is in metres and radians; robocal works in millimetres and radians. Lengths are
converted here, once (× 1000 in, ÷ 1000 out). Every malformed file raises ValueError naming the
element (`joint 'elbow': …`, `link 'tool0': …`) and what was expected.
"""

from __future__ import annotations

import math
import os
import re
import xml.etree.ElementTree as ET
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from xml.parsers import expat

import numpy as np

from ..geometry import invert_transform
from ..models.convert import frame_before_motion, frames_at, to_mdh
from ..models.urdf import (
    ORIGIN_ANGLES,
    ORIGIN_KEYS,
    UrdfJoint,
    UrdfJointType,
    origin_parameter_names,
    rpy_from_matrix,
)
from ..robot import Convention, Joint, JointType, Robot
from ..typing import FloatArray

MM_PER_M = 1000.0
#: Limits given to a continuous joint (it has none in the URDF), rad.
CONTINUOUS_LIMIT = 2.0 * math.pi
#: A term that moved by less than this keeps its text on export: the rounding of unit
#: conversions (m ↔ mm, rad ↔ deg in a robot file), not a calibration.
UNCHANGED_MM = 1e-9
UNCHANGED_RAD = 1e-12
_CALIBRATABLE = tuple(t.value for t in UrdfJointType)
_OTHER_URDF_TYPES = ("floating", "planar")


@dataclass(frozen=True, eq=False)
class UrdfImport:
    """A robot read from a URDF, with what the reader had to decide.

    Attributes:
        robot: the robot (convention URDF, or MDH when asked for).
        urdf_name: the `<robot name>` of the file.
        root_link: the root link of the URDF (the robot's base frame maps world → root link).
        tcp_link: the link the chain ends at (the tool frame maps it → TCP).
        left_out: links of the file not on the chain from root to TCP link, in file order.
        warnings: continuous-joint limits, left-out links, normalised axes, the MDH conversion.
    """

    robot: Robot
    urdf_name: str
    root_link: str
    tcp_link: str
    left_out: tuple[str, ...]
    warnings: tuple[str, ...]


@dataclass(frozen=True)
class _Joint:
    """One `<joint>` element as read (SI units), before it is put on a chain."""

    name: str
    type: str
    parent: str
    child: str
    xyz: tuple[float, float, float]
    rpy: tuple[float, float, float]
    element: ET.Element


# --- reading ----------------------------------------------------------------------------
def _encoded(source: str | bytes) -> tuple[bytes, str | None]:
    """(bytes, the encoding expat must use or None for the file's own declaration)."""
    if isinstance(source, str):
        return source.encode("utf-8"), "utf-8"
    if source[:2] in (b"\xff\xfe", b"\xfe\xff"):
        raise ValueError("URDF bytes: expected UTF-8 or another ASCII-compatible encoding, got UTF-16 "
                         "(a byte-order mark); pass the decoded text instead")
    return bytes(source), None


def _parse(source: str | bytes) -> ET.Element:
    data, encoding = _encoded(source)
    try:
        parser = ET.XMLParser(encoding=encoding)
        parser.feed(data)
        root = parser.close()
    except ET.ParseError as exc:
        raise ValueError(f"not a URDF: the text is not well-formed XML ({exc})") from None
    if root.tag != "robot":
        raise ValueError(f"not a URDF: expected a <robot> root element, got <{root.tag}>")
    return root


def _numbers(text: str, what: str, count: int = 3) -> tuple[float, ...]:
    tokens = text.split()
    try:
        values = tuple(float(t) for t in tokens)
    except ValueError:
        values = ()
    if len(values) != count or not all(math.isfinite(v) for v in values):
        expected = "a finite number" if count == 1 else f"{count} finite numbers"
        raise ValueError(f"{what}: expected {expected}, got {text!r}")
    return values


def _triple(text: str, what: str) -> tuple[float, float, float]:
    x, y, z = _numbers(text, what)
    return x, y, z


def _link_attribute(el: ET.Element, tag: str, joint: str) -> str:
    sub = el.find(tag)
    link = None if sub is None else sub.get("link")
    if not link:
        raise ValueError(f'joint {joint!r}: expected a <{tag} link="…"/> element')
    return link


def _read_joint(el: ET.Element, k: int, links: set[str]) -> _Joint:
    name = el.get("name")
    if not name:
        raise ValueError(f"joint #{k + 1}: expected a name attribute")
    jtype = el.get("type")
    if jtype not in _CALIBRATABLE + _OTHER_URDF_TYPES:
        raise ValueError(f"joint {name!r}: unsupported type {jtype!r}, expected one of {list(_CALIBRATABLE)}")
    parent, child = _link_attribute(el, "parent", name), _link_attribute(el, "child", name)
    for role, link in (("parent", parent), ("child", child)):
        if link not in links:
            raise ValueError(f"joint {name!r}: {role} link {link!r} is not a <link> of the robot")
    origin = el.find("origin")
    xyz = rpy = (0.0, 0.0, 0.0)
    if origin is not None:
        xyz = _triple(origin.get("xyz", "0 0 0"), f"joint {name!r}: <origin xyz>")
        rpy = _triple(origin.get("rpy", "0 0 0"), f"joint {name!r}: <origin rpy>")
    return _Joint(name, jtype, parent, child, xyz, rpy, el)


def _tree(root: ET.Element) -> tuple[list[str], dict[str, _Joint], dict[str, _Joint], str]:
    """(links in file order, joints by name, each child link's joint, the root link)."""
    links: list[str] = []
    for k, el in enumerate(root.findall("link")):
        name = el.get("name")
        if not name:
            raise ValueError(f"link #{k + 1}: expected a name attribute")
        if name in links:
            raise ValueError(f"link {name!r}: defined twice, expected unique link names")
        links.append(name)
    if not links:
        raise ValueError("not a URDF robot: expected at least one <link>")
    link_set = set(links)
    joints: dict[str, _Joint] = {}
    parent_joint: dict[str, _Joint] = {}
    for k, el in enumerate(root.findall("joint")):
        j = _read_joint(el, k, link_set)
        if j.name in joints:
            raise ValueError(f"joint {j.name!r}: defined twice, expected unique joint names")
        joints[j.name] = j
        if j.child in parent_joint:
            raise ValueError(f"link {j.child!r}: has two parents (joints {parent_joint[j.child].name!r} and "
                             f"{j.name!r}), expected a tree")
        parent_joint[j.child] = j
    for start in links:   # every link has at most one parent: walking up ends at a root or cycles
        seen = [start]
        link = start
        while link in parent_joint:
            link = parent_joint[link].parent
            if link in seen:
                loop = seen[seen.index(link):]
                through = [parent_joint[lk].name for lk in loop]
                raise ValueError(f"link {link!r}: the joints {through} form a cycle through links {loop}, "
                                 f"expected a tree")
            seen.append(link)
    roots = [lk for lk in links if lk not in parent_joint]
    if len(roots) != 1:
        raise ValueError(f"links {roots}: several root links, expected one (a URDF is one tree)")
    return links, joints, parent_joint, roots[0]


def _default_tcp(root: str, joints: dict[str, _Joint]) -> str:
    """The last link of the unbranched chain from the root."""
    children: dict[str, list[_Joint]] = {}
    for j in joints.values():
        children.setdefault(j.parent, []).append(j)
    link = root
    while len(children.get(link, [])) == 1:
        link = children[link][0].child
    return link


def _movable(j: _Joint, warnings: list[str]) -> tuple[tuple[float, float, float], Joint]:
    """Unit axis and robocal joint (limits in rad / mm) of a movable joint on the chain."""
    el = j.element
    axis_el = el.find("axis")
    raw = _triple("1 0 0" if axis_el is None else axis_el.get("xyz", "1 0 0"), f"joint {j.name!r}: <axis xyz>")
    norm = math.sqrt(sum(v * v for v in raw))
    if norm == 0.0:
        raise ValueError(f"joint {j.name!r}: <axis xyz> is zero, expected a unit vector for a {j.type} joint")
    axis = (raw[0], raw[1], raw[2]) if norm == 1.0 else (raw[0] / norm, raw[1] / norm, raw[2] / norm)
    if abs(norm - 1.0) > 1e-9:
        warnings.append(f"joint {j.name!r}: axis {list(raw)} normalised to unit length")
    if j.type == "continuous":
        warnings.append(f"joint {j.name!r} is continuous: limits set to ±2π (±360°)")
        return axis, Joint(JointType.REVOLUTE, -CONTINUOUS_LIMIT, CONTINUOUS_LIMIT)
    limit = el.find("limit")
    if limit is None:
        raise ValueError(f'joint {j.name!r}: expected a <limit lower="…" upper="…"/> element '
                         f"(required for a {j.type} joint)")
    lo, hi = (_numbers(limit.get(k, "0"), f"joint {j.name!r}: <limit {k}>", 1)[0] for k in ("lower", "upper"))
    if not lo < hi:
        raise ValueError(f"joint {j.name!r}: expected <limit> with lower < upper, got lower={lo} upper={hi}")
    if j.type == "prismatic":
        return axis, Joint(JointType.PRISMATIC, lo * MM_PER_M, hi * MM_PER_M)
    return axis, Joint(JointType.REVOLUTE, lo, hi)


def origin_values(xyz: Sequence[float], rpy: Sequence[float]) -> dict[str, float]:
    """A URDF origin (m, rad) as origin-parameter components (mm, rad)."""
    values = dict(zip(("x", "y", "z"), (float(v) * MM_PER_M for v in xyz), strict=True))
    values.update(zip(("roll", "pitch", "yaw"), (float(v) for v in rpy), strict=True))
    return values


def robot_from_urdf(source: str | bytes, *, tcp_link: str | None = None, name: str | None = None,
                    as_mdh: bool = False) -> UrdfImport:
    """The robot of a URDF's serial chain from its root link to `tcp_link`.

    Args:
        source: the URDF text (str, or bytes in an ASCII-compatible encoding).
        tcp_link: the link the chain ends at; default the last link of the unbranched chain
            from the root (where the tree first branches, or its only leaf).
        name: the robot's name; default the `<robot name>`.
        as_mdh: convert to modified DH (`robocal.models.convert.to_mdh`): a minimal parameter
            set for identification instead of 6 origin terms per joint. Revolute joints only;
            the link frames become DH frames, so such a robot exports as a fresh URDF
            (`urdf_from_robot`), not into its source file.

    Returns:
        UrdfImport: the robot (base and tool frames identity), and the links left out.

    Raises:
        ValueError: not XML, no <robot>, a link or joint without a name or defined twice, a joint
            whose parent/child link is missing, a link with two parents, a cycle, several roots,
            an unknown joint type, a non-numeric origin/axis/limit, a zero axis, lower ≥ upper;
            on the chain: a floating or planar joint, a mimic joint, no movable joint; an unknown
            `tcp_link`. The message names the joint or link.
    """
    root = _parse(source)
    urdf_name = root.get("name") or "urdf robot"
    links, joints, parent_joint, root_link = _tree(root)
    tcp = _default_tcp(root_link, joints) if tcp_link is None else tcp_link
    if tcp not in set(links):
        raise ValueError(f"tcp_link {tcp!r}: not a link of the robot; links: {links}")
    path: list[_Joint] = []
    link = tcp
    while link in parent_joint:
        path.append(parent_joint[link])
        link = parent_joint[link].parent
    path.reverse()
    warnings: list[str] = []
    urdf_joints, origins, robot_joints = [], [], []
    for j in path:
        if j.type in _OTHER_URDF_TYPES:
            raise ValueError(f"joint {j.name!r}: {j.type} joints cannot be calibrated, expected one of "
                             f"{list(_CALIBRATABLE)} on the chain to TCP link {tcp!r}")
        mimic = j.element.find("mimic")
        if mimic is not None:
            raise ValueError(f"joint {j.name!r}: mimics joint {mimic.get('joint')!r}; mimic joints are not "
                             f"supported on the chain to TCP link {tcp!r}, expected independent joints")
        axis: tuple[float, float, float] = (1.0, 0.0, 0.0)
        if j.type != "fixed":
            axis, joint = _movable(j, warnings)
            robot_joints.append(joint)
        urdf_joints.append(UrdfJoint(j.name, UrdfJointType(j.type), j.parent, j.child, axis))
        origins.append(origin_values(j.xyz, j.rpy))
    if not robot_joints:
        raise ValueError(f"tcp_link {tcp!r}: no movable joint on the chain from root link {root_link!r}, "
                         f"expected at least one (name another TCP link)")
    on_chain = {root_link} | {j.child for j in path}
    left_out = tuple(lk for lk in links if lk not in on_chain)
    if left_out:
        warnings.append(f"left out {len(left_out)} link(s) not on the chain from root link {root_link!r} "
                        f"to TCP link {tcp!r}: {list(left_out)}")
    meta: dict[str, object] = {"source": f"urdf:{urdf_name}"}
    if left_out:
        meta["urdf_left_out"] = list(left_out)
    robot = Robot.from_table(name or urdf_name, Convention.URDF, robot_joints, origins, compensable=(),
                             meta=meta, urdf_joints=urdf_joints)
    if as_mdh:
        robot = to_mdh(robot)
        warnings.append(f"converted to MDH (beta joints {list(robot.beta_joints)}): the link frames are DH "
                        f"frames, so the calibrated robot exports as a fresh URDF, not into this file")
    return UrdfImport(robot=robot, urdf_name=urdf_name, root_link=root_link, tcp_link=tcp,
                      left_out=left_out, warnings=tuple(warnings))


def read_urdf(path: str | os.PathLike[str], *, tcp_link: str | None = None, name: str | None = None,
              as_mdh: bool = False) -> UrdfImport:
    """`robot_from_urdf` of a file. Raises ValueError (with the path) on malformed content."""
    path = Path(path)
    try:
        return robot_from_urdf(path.read_bytes(), tcp_link=tcp_link, name=name, as_mdh=as_mdh)
    except ValueError as exc:
        raise ValueError(f"{path}: {exc}") from None


# --- calibrated export: the user's file, its joint origins rewritten in place ---------------------
def _fmt(value: float) -> str:
    """Shortest text that reads back as exactly `value`."""
    return "0" if value == 0.0 else repr(float(value))


def _tag_end(data: bytes, start: int) -> int:
    """Index of the '>' closing the tag that opens at `start` (quotes may hold '>')."""
    quote = 0
    for i in range(start, len(data)):
        c = data[i]
        if quote:
            if c == quote:
                quote = 0
        elif c in b"\"'":
            quote = c
        elif c == ord(">"):
            return i
    raise AssertionError("unterminated tag in a document expat accepted")


def _positions(data: bytes, encoding: str | None) -> dict[str, tuple[int, int | None]]:
    """Joint name -> (byte offset of its start tag, of its first <origin> child's start tag or None)."""
    found: dict[str, tuple[int, int | None]] = {}
    depth = [0]
    current: list[str | None] = [None]
    parser = expat.ParserCreate(encoding)

    def start(tag: str, attrs: dict[str, str]) -> None:
        depth[0] += 1
        if depth[0] == 2 and tag == "joint":
            current[0] = attrs.get("name")
            if current[0] is not None and current[0] not in found:
                found[current[0]] = (parser.CurrentByteIndex, None)
        elif depth[0] == 3 and tag == "origin" and current[0] in found:
            name = current[0]
            assert name is not None
            joint_at, origin_at = found[name]
            if origin_at is None:
                found[name] = (joint_at, parser.CurrentByteIndex)

    def end(tag: str) -> None:
        if depth[0] == 2:
            current[0] = None
        depth[0] -= 1

    parser.StartElementHandler = start
    parser.EndElementHandler = end
    parser.Parse(data, True)
    return found


def _replace_tokens(text: str, new: dict[int, float]) -> str:
    """Replace the i-th whitespace-separated token of `text` for every i in `new`, keeping the spacing."""
    count = [0]

    def sub(m: re.Match[str]) -> str:
        i = count[0]
        count[0] += 1
        return _fmt(new[i]) if i in new else m.group(0)

    return re.sub(r"\S+", sub, text)


def _edit_origin_tag(tag: bytes, changes: dict[str, dict[int, float]]) -> bytes:
    """The `<origin …>` start tag with the changed components of xyz / rpy rewritten."""
    for attr, new in changes.items():
        pattern = re.compile(rb"(?<=\s)" + attr.encode() + rb"(\s*=\s*)([\"'])(.*?)\2", re.DOTALL)
        m = pattern.search(tag)
        if m is None:   # absent: the URDF default 0 0 0 with the changes, after the last attribute
            values = " ".join(_fmt(new.get(i, 0.0)) for i in range(3))
            insert = len(tag[:len(tag) - (2 if tag.endswith(b"/>") else 1)].rstrip())
            tag = tag[:insert] + f' {attr}="{values}"'.encode() + tag[insert:]
            continue
        # latin-1 maps every byte to one character and back: whatever else the value holds is kept
        value = _replace_tokens(m.group(3).decode("latin-1"), new).encode("latin-1")
        tag = tag[:m.start(3)] + value + tag[m.end(3):]
    return tag


def _changes(robot: Robot, uj: UrdfJoint, before: dict[str, float]) -> dict[str, dict[int, float]]:
    """Per attribute (xyz, rpy): component index -> new SI value, for the terms the robot changed."""
    values = robot.as_dict()
    names = dict(zip(ORIGIN_KEYS, origin_parameter_names(uj.name), strict=True))
    out: dict[str, dict[int, float]] = {}
    for attr, comps in (("xyz", ("x", "y", "z")), ("rpy", ("roll", "pitch", "yaw"))):
        for i, comp in enumerate(comps):
            now = values[names[comp]]
            tol = UNCHANGED_RAD if comp in ORIGIN_ANGLES else UNCHANGED_MM
            if abs(now - before[comp]) > tol:
                out.setdefault(attr, {})[i] = now if comp in ORIGIN_ANGLES else now / MM_PER_M
    return out


def _check_source(robot: Robot, source: str | bytes) -> UrdfImport:
    """The source read along the robot's own chain; ValueError when it is not the robot's URDF."""
    if robot.convention is not Convention.URDF:
        raise ValueError(f"calibrated_urdf needs a urdf robot, got {robot.convention.value}: write a fresh URDF "
                         f"with urdf_from_robot")
    imported = robot_from_urdf(source, tcp_link=robot.urdf_joints[-1].child)
    theirs = imported.robot.urdf_joints
    if len(theirs) != len(robot.urdf_joints) or theirs[0].parent != robot.urdf_joints[0].parent:
        raise ValueError(f"the source URDF is not this robot's: its chain to {robot.urdf_joints[-1].child!r} has "
                         f"joints {[j.name for j in theirs]}, the robot {[j.name for j in robot.urdf_joints]}")
    for mine, other in zip(robot.urdf_joints, theirs, strict=True):
        same = (mine.name, mine.type, mine.parent, mine.child) == (other.name, other.type, other.parent, other.child)
        if not same or (mine.type.is_movable and not np.allclose(mine.axis, other.axis, rtol=0, atol=1e-12)):
            raise ValueError(f"joint {mine.name!r}: the source URDF has {other}, the robot {mine}")
    return imported


def calibrated_urdf(robot: Robot, source: str | bytes) -> str | bytes:
    """The source URDF with the robot's joint origins written into it, and nothing else changed.

    Only the `<origin xyz rpy>` numbers of joints on the robot's chain that differ from the
    source (by more than `UNCHANGED_MM` / `UNCHANGED_RAD`) are rewritten, component by
    component, in place in the text; a joint without an `<origin>` gets one. Everything else —
    links, inertias, visuals, collisions, limits, unknown tags and attributes, comments,
    namespaces, layout — is kept byte for byte, so an unchanged robot gives back the source.
    The robot's base frame (world → root link) and tool frame (TCP link → TCP) are the
    instrument registration and TCP offset: they are not joints of the URDF and are not written.

    Args:
        robot: a URDF robot (e.g. identified from one `robot_from_urdf` gave).
        source: the URDF it was read from (str, or bytes in an ASCII-compatible encoding).

    Returns:
        The calibrated URDF, str or bytes as `source`.

    Raises:
        ValueError: the robot is not a URDF robot, or the source is not its URDF (other
            joints, links, types or axes on the chain).
    """
    imported = _check_source(robot, source)
    data, encoding = _encoded(source)
    positions = _positions(data, encoding)
    values = imported.robot.as_dict()
    edits: list[tuple[int, int, bytes]] = []   # (start, stop, replacement)
    for uj in robot.urdf_joints:
        before = {k: values[nm] for k, nm in zip(ORIGIN_KEYS, origin_parameter_names(uj.name), strict=True)}
        changes = _changes(robot, uj, before)
        if not changes:
            continue
        joint_at, origin_at = positions[uj.name]
        if origin_at is None:
            new = {attr: changes.get(attr, {}) for attr in ("xyz", "rpy")}
            text = " ".join(f'{attr}="{" ".join(_fmt(v.get(i, 0.0)) for i in range(3))}"' for attr, v in new.items())
            at = _tag_end(data, joint_at) + 1
            edits.append((at, at, f"<origin {text}/>".encode()))
        else:
            stop = _tag_end(data, origin_at) + 1
            edits.append((origin_at, stop, _edit_origin_tag(data[origin_at:stop], changes)))
    out = data
    for start_at, stop_at, replacement in sorted(edits, reverse=True):
        out = out[:start_at] + replacement + out[stop_at:]
    return out.decode("utf-8") if isinstance(source, str) else out


# --- a fresh URDF of any robot ------------------------------------------------------------------
def _origin_element(parent: ET.Element, T: FloatArray) -> None:
    roll, pitch, yaw = rpy_from_matrix(T[:3, :3])
    xyz = " ".join(_fmt(float(v) / MM_PER_M) for v in T[:3, 3])
    ET.SubElement(parent, "origin", xyz=xyz, rpy=" ".join(_fmt(v) for v in (roll, pitch, yaw)))


def _joint_element(robot_el: ET.Element, name: str, jtype: str, parent: str, child: str, T: FloatArray) -> ET.Element:
    el = ET.SubElement(robot_el, "joint", name=name, type=jtype)
    ET.SubElement(el, "parent", link=parent)
    ET.SubElement(el, "child", link=child)
    _origin_element(el, T)
    ET.SubElement(robot_el, "link", name=child)
    return el


def urdf_from_robot(robot: Robot, *, name: str | None = None) -> str:
    """A fresh URDF with the robot's kinematics: one link per joint frame.

    Links `world` → `base` (the base frame) → `link1` … `linkN` → `flange` → `tcp` (the tool
    frame). Link i is the frame after joint i's motion at q = 0, so joint i's `<origin>` is
    the constant transform from link i−1 and its `<axis>` the coordinate axis the chain moves
    it about (or along); FK of the file equals the robot's for every q. Joint limits are the
    robot's; effort and velocity limits, unknown to robocal, are written as 0. There are no
    visuals or inertias: for a URDF robot that came from a file, `calibrated_urdf` keeps them.

    Args:
        robot: any robot (DH, MDH, MCPC, URDF).
        name: `<robot name>`; default the robot's name.

    Returns:
        The URDF text (UTF-8, with an XML declaration).
    """
    chain, params = robot.chain, robot.params
    named = frames_at(robot, np.zeros(robot.n_joints))
    robot_el = ET.Element("robot", name=name or robot.name)
    robot_el.append(ET.Comment(f" written by robocal from {robot.name!r} ({robot.convention.value}); "
                               f"lengths in m, angles in rad "))
    ET.SubElement(robot_el, "link", name="world")
    _joint_element(robot_el, "base_joint", "fixed", "world", "base", named["base"])
    previous, T_prev = "base", named["base"]
    for j, joint in enumerate(robot.joints):
        k = int(np.nonzero(chain.joint == j)[0][0])
        motion = int(chain.motion[k])
        T_link = frame_before_motion(chain, params, k + 1)   # the frame after joint j's motion, at q = 0
        child = f"link{j + 1}"
        el = _joint_element(robot_el, f"joint{j + 1}", joint.type.value, previous, child,
                            invert_transform(T_prev) @ T_link)
        axis = ["0", "0", "0"]
        axis[motion % 3] = "1"
        ET.SubElement(el, "axis", xyz=" ".join(axis))
        scale = 1.0 if joint.type is JointType.REVOLUTE else 1.0 / MM_PER_M
        ET.SubElement(el, "limit", lower=_fmt(joint.lower * scale), upper=_fmt(joint.upper * scale),
                      effort="0", velocity="0")
        previous, T_prev = child, T_link
    _joint_element(robot_el, "flange_joint", "fixed", previous, "flange", invert_transform(T_prev) @ named["flange"])
    _joint_element(robot_el, "tool_joint", "fixed", "flange", "tcp", invert_transform(named["flange"]) @ named["tcp"])
    ET.indent(robot_el, space="  ")
    return '<?xml version="1.0" encoding="utf-8"?>\n' + ET.tostring(robot_el, encoding="unicode") + "\n"


def write_urdf(robot: Robot, path: str | os.PathLike[str], *, source: str | bytes | None = None) -> None:
    """Write `calibrated_urdf(robot, source)` when a source is given, else `urdf_from_robot(robot)`."""
    path = Path(path)
    if source is None:
        path.write_text(urdf_from_robot(robot), encoding="utf-8")
        return
    out = calibrated_urdf(robot, source)
    if isinstance(out, str):
        path.write_text(out, encoding="utf-8")
    else:
        path.write_bytes(out)

