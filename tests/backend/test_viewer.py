"""The 3D view: the scene helper on a real viser server, the viewer on a database holding
finished runs (arms = robocal FK of the nominal and calibrated robots), `/api/viewer`, and
viser's client page served from the installed package."""

from __future__ import annotations

import base64
import contextlib
import html
import http.client
import inspect
import itertools
import logging
import math
import os
import re
import socket
import time
import urllib.request
from collections.abc import Iterator
from dataclasses import asdict
from pathlib import Path

import msgspec
import numpy as np
import pytest
import viser
import websockets.sync.client
from fastapi.testclient import TestClient
from markdown_it import MarkdownIt
from scipy.spatial.transform import Rotation
from sqlalchemy import insert
from viser._messages import ViewerCameraMessage
from websockets.exceptions import InvalidStatus

import robocal
from robocal.io.robot_file import robot_from_dict
from robocal.kinematics import link_frames, tcp_position
from robocal.measure.virtual import Instrument, measure, simulate_campaign
from robocal.plan import sample_regular_joints
from robocal_workbench.backend.core.db import utcnow
from robocal_workbench.backend.main import create_app
from robocal_workbench.backend.models import CampaignRow, CampaignStatus, JobStatus, MeasurementRow
from robocal_workbench.backend.models import Instrument as InstrumentKind
from robocal_workbench.backend.services.robots import load_robot_model
from robocal_workbench.backend.viewer import guard as viewer_guard
from robocal_workbench.backend.viewer import gui as viewer_gui
from robocal_workbench.backend.viewer import server as viewer_server
from robocal_workbench.backend.viewer.guard import COOKIE_NAME, VISER_VERSION, ViewerGuard
from robocal_workbench.backend.viewer.scene import (
    CALIBRATED_COLOR,
    NOMINAL_COLOR,
    VIRIDIS,
    ArmScene,
    auto_exaggeration,
    color_top_mm,
    error_colors,
    exaggerate_frames,
    nice_step,
    residual_segments,
    scene_frames,
    to_scene_m,
    wxyz_from_matrix,
)
from robocal_workbench.backend.viewer.server import ViewerHandle
from robocal_workbench.backend.viewer.start import start_viewer
from robocal_workbench.backend.viewer.tab import ClientView, worst_pose
from robocal_workbench.backend.viewer.text import Markdown, to_markdown, to_plain
from robocal_workbench.backend.worker import queue
from robocal_workbench.backend.worker.tasks import JobContext

from .conftest import make_settings

TRACKER = Instrument("tracker", "gaussian", 0.02, 0.0)
F32 = dict(rtol=0.0, atol=2e-6)   # viser stores batched geometry as float32 (m)


# --- the scene helper -----------------------------------------------------------------------------
@pytest.fixture
def server() -> Iterator[viser.ViserServer]:
    s = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    try:
        yield s
    finally:
        s.stop()


def test_conversions_mm_to_m_and_wxyz() -> None:
    robot = robocal.load_robot("rs010n")
    q = np.radians([10.0, -20.0, 30.0, 40.0, -50.0, 60.0])
    T = link_frames(robot, q)
    positions, wxyz = scene_frames(T)
    np.testing.assert_allclose(positions, T[:, :3, 3] / 1000.0, rtol=0, atol=1e-15)
    np.testing.assert_allclose(to_scene_m([[1500.0, -2.5, 0.0]]), [[1.5, -0.0025, 0.0]], rtol=0, atol=1e-15)
    # scalar-first, and the same rotation back through scipy
    np.testing.assert_allclose(wxyz_from_matrix(np.eye(3)), [1.0, 0.0, 0.0, 0.0], atol=1e-15)
    np.testing.assert_allclose(wxyz_from_matrix(Rotation.from_euler("z", 90, degrees=True).as_matrix()),
                               [math.sqrt(0.5), 0.0, 0.0, math.sqrt(0.5)], atol=1e-12)
    back = Rotation.from_quat(wxyz, scalar_first=True).as_matrix()
    np.testing.assert_allclose(back, T[:, :3, :3], rtol=0, atol=1e-9)
    seg = residual_segments([[1000.0, 0.0, 0.0]], [[0.0, 0.5, -1.0]], 100.0)
    np.testing.assert_allclose(seg, [[[1.0, 0.0, 0.0], [1.0, 0.05, -0.1]]], rtol=0, atol=1e-15)


def test_exaggerate_frames_scales_the_difference() -> None:
    robot = robocal.load_robot("rs010n")
    q = np.radians([10.0, -20.0, 30.0, 40.0, -50.0, 60.0])
    ref = link_frames(robot, q)
    other = link_frames(robot.with_params({"theta_off[2]": robot.params[robot.index("theta_off[2]")] + 1e-3,
                                           "a[2]": robot.params[robot.index("a[2]")] + 0.8}), q)
    np.testing.assert_array_equal(exaggerate_frames(ref, other, 1.0), other)
    big = exaggerate_frames(ref, other, 10.0)
    np.testing.assert_allclose(big[:, :3, 3], ref[:, :3, 3] + 10.0 * (other[:, :3, 3] - ref[:, :3, 3]),
                               rtol=0, atol=1e-9)

    def rel(T):
        return Rotation.from_matrix(np.swapaxes(ref[:, :3, :3], -1, -2) @ T[:, :3, :3]).as_rotvec()

    np.testing.assert_allclose(rel(big), 10.0 * rel(other), rtol=0, atol=1e-12)
    np.testing.assert_allclose(np.swapaxes(big[:, :3, :3], -1, -2) @ big[:, :3, :3],
                               np.broadcast_to(np.eye(3), big[:, :3, :3].shape), rtol=0, atol=1e-12)
    assert np.abs(rel(other)).max() > 1e-4   # the check above compares real rotations


@pytest.mark.parametrize("call, match", [
    (lambda: scene_frames(np.zeros((3, 4))), r"frames_mm with shape \(F, 4, 4\), got \(3, 4\)"),
    (lambda: scene_frames(np.full((2, 4, 4), np.nan)), "finite frames_mm"),
    (lambda: wxyz_from_matrix(np.zeros(3)), r"shape \(\.\.\., 3, 3\), got \(3,\)"),
    (lambda: residual_segments(np.zeros((2, 3)), np.zeros((3, 3)), 1.0), r"shape of start_mm \(2, 3\), got \(3, 3\)"),
    (lambda: residual_segments(np.zeros((2, 3)), np.zeros((2, 2)), 1.0), r"error_mm with shape \(N, 3\)"),
    (lambda: residual_segments(np.zeros((2, 3)), np.zeros((2, 3)), 0.0), "exaggeration > 0, got 0.0"),
    (lambda: exaggerate_frames(np.tile(np.eye(4), (3, 1, 1)), np.tile(np.eye(4), (2, 1, 1)), 2.0),
     r"shape of reference_mm \(3, 4, 4\), got \(2, 4, 4\)"),
    (lambda: exaggerate_frames(np.tile(np.eye(4), (2, 1, 1)), np.tile(np.eye(4), (2, 1, 1)), float("nan")),
     "factor > 0, got nan"),
])
def test_scene_inputs_are_checked(call, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        call()


def test_arm_scene_adds_nodes_in_metres(server: viser.ViserServer) -> None:
    robot = robocal.load_robot("rs010n").with_frames(tool={"z": 100.0})
    q = np.radians([5.0, 30.0, -20.0, 10.0, 45.0, -30.0])
    T = link_frames(robot, q)
    scene = ArmScene(server)
    scene.show_arm("/nominal", T, NOMINAL_COLOR)
    with pytest.raises(ValueError, match="root node name"):
        scene.show_arm("nominal", T, NOMINAL_COLOR)
    with pytest.raises(ValueError, match="at least 2 frames"):
        scene.show_arm("/one", T[:1], NOMINAL_COLOR)

    get = server.scene.get_handle_by_name
    for name in ("/nominal", "/nominal/links", "/nominal/frames", "/nominal/tcp"):
        assert get(name) is not None, name
    p_m = T[:, :3, 3] / 1000.0
    # the links' cylinders: their geometry is checked in test_links_are_cylinders_between_the_joint_origins
    assert tuple(get("/nominal/links").color) == NOMINAL_COLOR
    axes = get("/nominal/frames")
    np.testing.assert_allclose(axes.batched_positions, p_m[:-1], **F32)
    np.testing.assert_allclose(Rotation.from_quat(axes.batched_wxyzs, scalar_first=True).as_matrix(),
                               T[:-1, :3, :3], rtol=0, atol=1e-6)
    tcp = get("/nominal/tcp")   # a frame node keeps float64: exact
    np.testing.assert_allclose(tcp.position, p_m[-1], rtol=0, atol=1e-12)
    np.testing.assert_allclose(Rotation.from_quat(tcp.wxyz, scalar_first=True).as_matrix(), T[-1, :3, :3],
                               rtol=0, atol=1e-12)

    pts_mm = np.array([[1000.0, 200.0, 300.0], [-500.0, 0.0, 1250.0]])
    err_mm = np.array([[0.1, -0.2, 0.3], [1.0, 0.0, -0.5]])
    scene.show_points("/measured", pts_mm, (0, 200, 0))
    np.testing.assert_allclose(get("/measured/points").points, pts_mm / 1000.0, **F32)
    assert get("/measured/points").points.dtype == np.float32
    scene.show_residuals("/residuals/calibrated", pts_mm, err_mm, 50.0, CALIBRATED_COLOR)
    seg = get("/residuals/calibrated/segments").points
    np.testing.assert_allclose(seg[:, 0], pts_mm / 1000.0, **F32)
    np.testing.assert_allclose(seg[:, 1], (pts_mm + 50.0 * err_mm) / 1000.0, **F32)

    scene.set_visible("/nominal", False)
    assert get("/nominal").visible is False
    scene.show_points("/measured", np.zeros((0, 3)), (0, 200, 0))   # nothing to show: node removed
    assert get("/measured/points") is None and get("/measured") is not None
    scene.clear("/nominal")
    assert get("/nominal/links") is None and get("/nominal/tcp") is None


# --- a database with finished runs ------------------------------------------------------------------
def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _add_campaign(factory, robot_id: int, data, name: str) -> int:
    with factory() as s:
        meta = {"simulated": {"instrument": asdict(TRACKER), "job_id": None}}
        row = CampaignRow(name=name, robot_id=robot_id, instrument=InstrumentKind.SIMULATED, frame_notes="",
                          status=CampaignStatus.CLOSED, n_poses=data.n_poses, has_orientation=False, units={},
                          meta=meta, created_at=utcnow(), closed_at=utcnow())
        s.add(row)
        s.flush()
        s.execute(insert(MeasurementRow), [
            {"campaign_id": row.id, "seq": i, "pose_id": str(pid), "q": data.q[i].tolist(),
             "x": float(data.position[i, 0]), "y": float(data.position[i, 1]), "z": float(data.position[i, 2])}
            for i, pid in enumerate(data.ids)])
        s.commit()
        return row.id


def _execute_queued(factory) -> None:
    """Claim and run every queued job here, as a worker would."""
    from robocal_workbench.backend.services.runs import execute_run

    while (job := queue.claim(factory, "test")) is not None:
        execute_run(JobContext(job_id=job.id, kind=job.kind, payload=dict(job.payload), session_factory=factory,
                               report=lambda f, m: False, lease=job.lease))
        queue.finish(factory, job.id, JobStatus.SUCCEEDED, lease=job.lease, message="done")


def _post_run(client: TestClient, *, headers: dict[str, str] | None = None, **body) -> int:
    r = client.post("/api/runs", json=body, headers=headers)
    assert r.status_code == 202, r.text
    return r.json()["run"]["id"]


@pytest.fixture
def viewer_client(tmp_path: Path) -> Iterator[TestClient]:
    """The app with its viewer on a free port; base URL on 127.0.0.1 so its viewer URL is fetchable."""
    app = create_app(make_settings(tmp_path, viewer=True, viewer_port=_free_port()))
    with TestClient(app, base_url="http://127.0.0.1") as c:
        yield c


def _seed_runs(client: TestClient, *, headers: dict[str, str] | None = None, robot_name: str | None = None,
               campaign_name: str = "ident", pose_ids: list[str] | None = None) -> dict[str, int]:
    """Finished runs: 'full' on a validation campaign, 'frames' on a split; 'queued' unsolved."""
    body = {"builtin": "rs010n", "tool": {"z": 100.0}} | ({} if robot_name is None else {"name": robot_name})
    r = client.post("/api/robots", json=body, headers=headers)
    assert r.status_code == 201, r.text
    robot_id = r.json()["id"]
    factory = client.app.state.session_factory
    with factory() as s:
        nominal = load_robot_model(s, robot_id)
    true, ident = simulate_campaign(nominal, n_poses=40, rng=0, sigma=(0.5, math.radians(0.03)), instrument=TRACKER)
    rng = np.random.default_rng(7)
    valid = measure(true, sample_regular_joints(nominal, 12, rng), TRACKER, rng,
                    ids=pose_ids or [f"V{i}" for i in range(12)])
    cid = _add_campaign(factory, robot_id, ident, campaign_name)
    vid = _add_campaign(factory, robot_id, valid, f"{campaign_name} (validation)")

    def post(**kw):
        return _post_run(client, headers=headers, **kw)

    out = {"full": post(robot_id=robot_id, campaign_id=cid, validation_campaign_id=vid, scheme="full"),
           "frames": post(robot_id=robot_id, campaign_id=cid, scheme="frames", split={"fraction": 0.75, "seed": 3})}
    _execute_queued(factory)
    out["queued"] = post(robot_id=robot_id, campaign_id=cid, scheme="frames")
    out["robot_id"] = robot_id
    return out


@pytest.fixture
def runs(viewer_client: TestClient) -> dict[str, int]:
    """Finished runs: 'full' on a validation campaign, 'frames' on a split; 'queued' unsolved."""
    return _seed_runs(viewer_client)


def _models(client: TestClient, run_id: int) -> tuple[robocal.Robot, robocal.Robot, dict]:
    run = client.get(f"/api/runs/{run_id}").json()
    with client.app.state.session_factory() as s:
        nominal = load_robot_model(s, run["robot_id"])
    # the calibrated arm is the run result's robot file, read by robocal
    return nominal, robot_from_dict(run["result"]["calibrated_robot_file"]), run["result"]


def _node(view: ClientView, name: str):
    handle = view.target.scene.get_handle_by_name(name)
    assert handle is not None, f"no scene node {name}"
    return handle


def _camera_message() -> bytes:
    """What viser's client sends first: its camera (viser counts a client connected after it)."""
    msg = ViewerCameraMessage(wxyz=(1.0, 0.0, 0.0, 0.0), position=(2.0, -2.0, 1.5), fov=1.0, near=0.01, far=100.0,
                              image_height=600, image_width=800, look_at=(0.0, 0.0, 0.5), up_direction=(0.0, 0.0, 1.0))
    return msgspec.msgpack.encode(msg.as_serializable_dict())


@contextlib.contextmanager
def _tabs(viewer: ViewerHandle, n: int) -> Iterator[list[ClientView]]:
    """`n` browser tabs as viser sees them: websockets that sent their camera; their views."""
    before = set(viewer.views)
    sockets = [_ws(viewer.port, max_queue=None) for _ in range(n)]
    try:
        for ws in sockets:
            ws.send(_camera_message())
        deadline = time.monotonic() + 20
        while len(set(viewer.views) - before) < n:
            assert time.monotonic() < deadline, f"expected {n} new views, got {set(viewer.views) - before}"
            time.sleep(0.05)
        viewer.wait_idle()
        views = viewer.views
        yield [views[k] for k in sorted(set(views) - before)]
    finally:
        for ws in sockets:
            ws.close()


def _reach(nominal: robocal.Robot, measured_mm: np.ndarray) -> float:
    base = link_frames(nominal, np.zeros(nominal.n_joints))[0, :3, 3]
    return float(np.linalg.norm(measured_mm - base, axis=1).max())


def _one_two_five(x: float) -> float:
    """Independent of scene.nice_step: the candidates 1, 2, 5 × 10^k nearest to x on a log scale."""
    candidates = [m * 10.0 ** k for k in range(-4, 8) for m in (1, 2, 5)]
    return min(candidates, key=lambda c: abs(math.log(c / x)))


def test_viewer_shows_both_arms_at_the_same_joints(viewer_client: TestClient, runs: dict[str, int]) -> None:
    viewer: ViewerHandle = viewer_client.app.state.viewer
    assert isinstance(viewer, ViewerHandle)
    labels = viewer.refresh_runs()
    assert sorted(labels.values()) == sorted([runs["full"], runs["frames"]])   # finished runs only
    assert next(iter(labels.values())) == max(runs["full"], runs["frames"])   # newest first
    view = viewer.select_run(runs["full"])
    nominal, calibrated, result = _models(viewer_client, runs["full"])
    np.testing.assert_array_equal(view.calibrated.params, calibrated.params)
    assert not np.array_equal(calibrated.params, nominal.params)

    with _tabs(viewer, 1) as (tab,):
        assert tab.run is not None and tab.run.run_id == runs["full"]   # a new tab opens on the selected run
        assert tab.gui.run.value in labels and labels[tab.gui.run.value] == runs["full"]
        assert len(tab.gui.joints) == nominal.n_joints
        for slider, (lo, hi) in zip(tab.gui.joints, nominal.joint_limits, strict=True):     # limits in degrees
            assert slider.min == pytest.approx(math.degrees(lo)) and slider.max == pytest.approx(math.degrees(hi))

        def check_arms(q: np.ndarray, arm_k: float = 1.0) -> None:
            np.testing.assert_allclose(tab.joints, q, rtol=0, atol=1e-12)
            p_nom, p_cal = (tcp_position(r, q) / 1000.0 for r in (nominal, calibrated))
            np.testing.assert_allclose(_node(tab, "/nominal/tcp").position, p_nom, rtol=0, atol=1e-9)
            np.testing.assert_allclose(_node(tab, "/calibrated/tcp").position, p_nom + arm_k * (p_cal - p_nom),
                                       rtol=0, atol=1e-9)
            frames = link_frames(nominal, q)
            np.testing.assert_allclose(_node(tab, "/nominal/frames").batched_positions, frames[:-1, :3, 3] / 1000.0,
                                       **F32)
            np.testing.assert_allclose(_node(tab, "/nominal/joints").batched_positions, frames[:-1, :3, 3] / 1000.0,
                                       **F32)
            gap = np.linalg.norm(p_cal - p_nom)
            assert 1e-6 < gap < 0.05   # two different arms, a calibration apart (m)

        # the default pose: the validation pose with the largest calibrated error; the arm difference automatic
        e_cal = view.measured_mm - view.calibrated_mm
        worst = int(np.argmax(np.linalg.norm(e_cal, axis=1)))
        assert tab.gui.pose.value == view.pose_ids[worst]
        reach = _reach(nominal, view.measured_mm)
        gaps = np.linalg.norm(view.calibrated_mm - view.nominal_mm, axis=1)
        arm_k = float(tab.gui.arm_exaggeration.value)
        assert arm_k == _one_two_five(0.04 * reach / np.median(gaps)) and arm_k > 1
        check_arms(view.q[worst], arm_k)
        tab.gui.arm_exaggeration.value = 1.0
        viewer.wait_idle()
        check_arms(view.q[worst])

        tab.set_joints(np.zeros(nominal.n_joints))
        check_arms(np.zeros(nominal.n_joints))
        q = np.radians([20.0, 35.0, -15.0, 50.0, -40.0, 70.0])
        tab.set_joints(q)
        check_arms(q)
        # the GUI path: a slider moves both arms
        tab.gui.joints[1].value = 10.0
        viewer.wait_idle()
        q[1] = math.radians(10.0)
        check_arms(q)
        # a validation pose from the pose dropdown puts both arms there
        tab.gui.pose.value = "V3"
        viewer.wait_idle()
        check_arms(view.q[view.pose_ids.index("V3")])
        with pytest.raises(ValueError, match="expected 6 finite joint values"):
            tab.set_joints([0.0, 0.0])

        # validation points and error vectors (measured − prediction) × exaggeration
        assert view.pose_ids == tuple(result["validation"]["pose_ids"])
        np.testing.assert_allclose(_node(tab, "/measured/points").points, view.measured_mm / 1000.0, **F32)
        np.testing.assert_allclose(e_cal, result["validation"]["errors_after_mm"], rtol=0, atol=1e-9)
        np.testing.assert_allclose(view.measured_mm - view.nominal_mm, result["validation"]["errors_before_mm"],
                                   rtol=0, atol=1e-9)
        # the automatic exaggeration: the median calibrated error drawn 4 % of the reach, on 1-2-5
        k_auto = float(tab.gui.exaggeration.value)
        assert k_auto == _one_two_five(0.04 * reach / np.median(np.linalg.norm(e_cal, axis=1)))
        drawn = k_auto * np.median(np.linalg.norm(e_cal, axis=1))
        assert 0.04 * reach / 2.5 < drawn < 0.04 * reach * 2.5   # 1-2-5 rounding is within a factor 2.5
        tab.gui.exaggeration.value = 250.0
        viewer.wait_idle()
        validation = result["validation"]
        for root, pred, errors in (("/residuals/calibrated", view.calibrated_mm, validation["errors_after_mm"]),
                                   ("/residuals/nominal", view.nominal_mm, validation["errors_before_mm"])):
            seg = _node(tab, f"{root}/segments").points
            np.testing.assert_allclose(seg[:, 0], pred / 1000.0, **F32)
            np.testing.assert_allclose(seg[:, 1], (pred + 250.0 * np.array(errors)) / 1000.0, **F32)
        assert tab.exaggeration_overridden
        viewer.submit(tab._automatic).result(10)   # what a click on "Automatic error ×" queues
        assert float(tab.gui.exaggeration.value) == k_auto and not tab.exaggeration_overridden
        # colours of the calibrated errors grow with their size (viridis: the sum of R+G rises)
        colors = _node(tab, "/residuals/calibrated/segments").colors[:, 0].astype(float)
        order = np.argsort(np.linalg.norm(e_cal, axis=1))
        brightness = colors[order, 0] * 0.3 + colors[order, 1] * 0.6 + colors[order, 2] * 0.1
        assert np.all(np.diff(brightness) >= -1.0) and brightness[-1] > brightness[0] + 40
        assert "mm" in tab.gui.scale.content and "median" in tab.gui.scale.content
        bar = _node(tab, "/scale/bar").points
        bar_m = np.linalg.norm(bar[0, 1] - bar[0, 0])
        e_bar = _one_two_five(np.median(np.linalg.norm(e_cal, axis=1)))
        np.testing.assert_allclose(bar_m, k_auto * e_bar / 1000.0, rtol=1e-5)

        # toggles hide a root (and its children); the nominal errors start hidden
        assert _node(tab, "/residuals/nominal").visible is False
        tab.gui.show_measured.value = False
        viewer.wait_idle()
        assert _node(tab, "/measured").visible is False and _node(tab, "/residuals/calibrated").visible is True
        assert _node(tab, "/nominal").visible is True

        # the split run: its held-out poses of the identification campaign; the dropdown selects too
        frames_label = next(lbl for lbl, rid in labels.items() if rid == runs["frames"])
        tab.gui.run.value = frames_label
        viewer.wait_idle()
        assert tab.run is not None and tab.run.run_id == runs["frames"]
        assert viewer.run is not None and viewer.run.run_id == runs["full"]   # this tab's choice only
        _n2, c2, r2 = _models(viewer_client, runs["frames"])
        assert tab.run.pose_ids == tuple(r2["validation"]["pose_ids"]) and len(tab.run.pose_ids) == 10
        tab.gui.arm_exaggeration.value = 1.0
        viewer.wait_idle()
        np.testing.assert_allclose(_node(tab, "/calibrated/tcp").position, tcp_position(c2, tab.joints) / 1000,
                                   rtol=0, atol=1e-9)
        np.testing.assert_allclose(tab.run.measured_mm - tab.run.calibrated_mm, r2["validation"]["errors_after_mm"],
                                   rtol=0, atol=1e-9)


def test_each_tab_keeps_its_own_settings(viewer_client: TestClient, runs: dict[str, int]) -> None:
    viewer: ViewerHandle = viewer_client.app.state.viewer
    viewer.select_run(runs["full"])
    with _tabs(viewer, 2) as (a, b):
        assert a.target is not b.target and a.gui.exaggeration is not b.gui.exaggeration
        k = float(b.gui.exaggeration.value)
        a.gui.exaggeration.value = 3.0
        a.gui.show_nominal.value = False
        other = a.run.pose_ids[(worst_pose(a.run) + 1) % len(a.run.pose_ids)]
        a.gui.pose.value = other
        viewer.wait_idle()
        assert float(b.gui.exaggeration.value) == k and b.gui.show_nominal.value is True
        assert a.gui.pose.value == other and b.gui.pose.value == b.run.pose_ids[worst_pose(b.run)] != other
        seg_a, seg_b = (_node(t, "/residuals/calibrated/segments").points for t in (a, b))
        e = a.run.measured_mm - a.run.calibrated_mm
        np.testing.assert_allclose(seg_a[:, 1] - seg_a[:, 0], 3.0 * e / 1000.0, **F32)
        np.testing.assert_allclose(seg_b[:, 1] - seg_b[:, 0], k * e / 1000.0, rtol=1e-5, atol=2e-6)
        assert _node(a, "/nominal").visible is False and _node(b, "/nominal").visible is True
        # the server-wide scene holds no arm: it is all per tab
        assert viewer.server.scene.get_handle_by_name("/nominal/links") is None
        # the API's selection reaches every tab, and each keeps its own override
        viewer.select_run(runs["frames"])
        assert a.run.run_id == b.run.run_id == runs["frames"]
        assert float(a.gui.exaggeration.value) == 3.0 and a.exaggeration_overridden


def test_links_are_cylinders_between_the_joint_origins(server: viser.ViserServer) -> None:
    robot = robocal.load_robot("rs010n").with_frames(tool={"z": 100.0})
    q = np.radians([5.0, 30.0, -20.0, 10.0, 45.0, -30.0])
    T = link_frames(robot, q)                     # mm
    p_m = T[:, :3, 3] / 1000.0
    scene = ArmScene(server, link_radius_m=0.02)
    scene.show_arm("/nominal", T, NOMINAL_COLOR)
    links = server.scene.get_handle_by_name("/nominal/links")
    v = np.asarray(links.vertices, dtype=float)
    per = 2 * 16 + 2
    # the expected segments: consecutive origins that do not coincide, end to end from base to TCP
    seg = [(a, b) for a, b in itertools.pairwise(p_m) if np.linalg.norm(b - a) > 1e-9]
    assert v.shape == (len(seg) * per, 3)
    for i, (a, b) in enumerate(seg):
        chunk = v[i * per:(i + 1) * per]
        np.testing.assert_allclose(chunk[-2:], [a, b], **F32)              # cap centres at the two origins
        axis = (b - a) / np.linalg.norm(b - a)
        rim = chunk[:-2]
        t = (rim - a) @ axis
        radial = np.linalg.norm((rim - a) - np.outer(t, axis), axis=1)
        np.testing.assert_allclose(radial, 0.02, rtol=0, atol=2e-6)      # on a cylinder of the radius
        np.testing.assert_allclose(np.sort(np.unique(np.round(t, 5))), [0.0, np.linalg.norm(b - a)], atol=2e-5)
    faces = np.asarray(links.faces)
    assert faces.max() == len(v) - 1 and faces.shape == (len(seg) * 4 * 16, 3)
    np.testing.assert_allclose(server.scene.get_handle_by_name("/nominal/joints").batched_positions, p_m[:-1], **F32)


def test_error_colours_and_the_1_2_5_rule() -> None:
    m = np.linspace(0.0, 0.5, 50)
    c = error_colors(m, 0.5).astype(float)
    # viridis: luminance rises monotonically from dark purple to yellow-green
    lum = 0.2126 * c[:, 0] + 0.7152 * c[:, 1] + 0.0722 * c[:, 2]
    assert np.all(np.diff(lum) > 0)
    np.testing.assert_array_equal(error_colors(np.array([0.0, 9.0]), 0.5), [VIRIDIS[0], error_colors([0.5], 0.5)[0]])
    for x in (0.013, 0.9, 1.4, 3.3, 7.5, 450.0, 2.2e4):
        assert nice_step(x) == pytest.approx(_one_two_five(x))
    assert color_top_mm(np.array([0.31, 0.05])) == 0.5 and color_top_mm(np.array([2.0])) == 2.0
    rng = np.random.default_rng(1)
    e = rng.normal(0.0, 0.08, (25, 3))
    median = np.median(np.linalg.norm(e, axis=1))
    assert auto_exaggeration(e, 1500.0) == pytest.approx(_one_two_five(0.04 * 1500.0 / median))
    assert auto_exaggeration(np.zeros((3, 3)), 1500.0) == 1.0
    with pytest.raises(ValueError, match="finite value > 0"):
        nice_step(0.0)
    with pytest.raises(ValueError, match="colour scale top > 0"):
        error_colors(m, 0.0)


def test_api_viewer_selects_the_run_and_serves_the_client(viewer_client: TestClient, runs: dict[str, int]) -> None:
    viewer: ViewerHandle = viewer_client.app.state.viewer
    r = viewer_client.post("/api/viewer", json={"run_id": runs["full"]})
    assert r.status_code == 200, r.text
    body = r.json()
    assert body == {"url": f"http://127.0.0.1:{viewer.port}/", "port": viewer.port, "run_id": runs["full"],
                    "token_required": False}
    assert viewer.run is not None and viewer.run.run_id == runs["full"]
    assert viewer_client.get("/api/viewer").json()["run_id"] is None and viewer.run.run_id == runs["full"]
    # the dashboard's way: POST (a write: it changes what every open tab shows)
    r = viewer_client.post("/api/viewer", json={"run_id": runs["frames"]})
    assert r.status_code == 200 and r.json()["run_id"] == runs["frames"], r.text
    assert viewer.run.run_id == runs["frames"]
    assert viewer_client.post("/api/viewer", json={"run_id": 9999}).status_code == 404
    assert viewer_client.post("/api/viewer", json={"run_id": runs["queued"]}).status_code == 409
    assert viewer_client.post("/api/viewer", json={}).status_code == 422
    assert viewer_client.post("/api/viewer", json={"run_id": runs["full"]}).status_code == 200

    r = viewer_client.post("/api/viewer", json={"run_id": 9999})
    assert r.status_code == 404 and "9999" in r.json()["detail"]
    r = viewer_client.post("/api/viewer", json={"run_id": runs["queued"]})
    assert r.status_code == 409 and "no result" in r.json()["detail"]
    assert viewer.run.run_id == runs["full"]   # a refused selection changes nothing shown
    # GET only reads: a query string selects nothing (a GET must never change shared state)
    r = viewer_client.get("/api/viewer", params={"run_id": runs["frames"]})
    assert r.status_code == 200 and r.json()["run_id"] is None
    viewer.wait_idle()
    assert viewer.run.run_id == runs["full"]

    # viser's own client page, from the installed package (no internet)
    with urllib.request.urlopen(body["url"], timeout=10) as page:
        assert page.status == 200
        assert page.headers["Content-Type"].startswith("text/html")
        html = page.read()
    assert b"<html" in html.lower() and len(html) > 10_000


def test_api_viewer_is_503_when_off(client: TestClient) -> None:
    r = client.get("/api/viewer")
    assert r.status_code == 503
    assert r.json()["detail"] == "the 3D viewer is not running: it is off (ROBOCAL_VIEWER=false)"


def test_viewer_takes_the_next_port_and_reports_it(tmp_path: Path) -> None:
    busy = socket.socket()
    busy.bind(("127.0.0.1", 0))
    busy.listen()
    port = busy.getsockname()[1]
    try:
        settings = make_settings(tmp_path, viewer=True, viewer_port=port)
        with TestClient(create_app(settings), base_url="http://127.0.0.1") as c:
            viewer = c.app.state.viewer
            assert viewer is not None and viewer.port != port
            viewer.wait_idle()
            assert viewer.run is None and not viewer.views   # empty database
            assert c.get("/api/viewer").json()["url"] == f"http://127.0.0.1:{viewer.port}/"
    finally:
        busy.close()


def test_viewer_that_cannot_start_is_none_and_the_app_runs(tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                                        caplog: pytest.LogCaptureFixture) -> None:
    caplog.set_level(logging.ERROR, logger="robocal.viewer")
    # an address of no interface here (TEST-NET-3): refused before viser's port search
    settings = make_settings(tmp_path, viewer=True, viewer_port=0, host="203.0.113.7")
    assert start_viewer(settings=settings, factory=None) is None
    assert "cannot bind 203.0.113.7" in caplog.text

    def broken(**_kw):
        raise OSError("no ports left")

    monkeypatch.setattr(viewer_server.viser, "ViserServer", broken)
    settings = make_settings(tmp_path, viewer=True, viewer_port=0)
    with TestClient(create_app(settings)) as c:
        assert c.app.state.viewer is None
        r = c.get("/api/viewer")
        assert r.status_code == 503 and "failed to start" in r.json()["detail"]
        assert c.get("/api/health").json() == {"status": "ok"}
    assert "no ports left" in caplog.text


# --- what users name is shown, never run (issue 11) -------------------------------------------------
IFRAME = '<iframe srcdoc="<script>parent.alert(1)</script>">'
IMG = "<img src=x onerror=alert(1)>"
JS_LINK = "[x](javascript:alert(1))"
HOSTILE = [IFRAME, IMG, JS_LINK, "<javascript:alert(1)>", "<a href='javascript:alert(1)'>x</a>",
           '![i](x "t")', "**bold** _it_ `code` ~~s~~ # h", "a & b &lt; c \\<", "line\nbreak\r\x00\u202eevil",
           "| a | b |\n|---|---|\n| <b>c</b> | d |", "  <script>alert(1)</script>", "&#60;script&#62;"]
# viser's client: react-markdown with GFM and raw HTML passed through unsanitised (rehypeRawDom)
_MARKDOWN = MarkdownIt("commonmark", {"html": True}).enable(["table", "strikethrough"])
_CONTROL = re.compile(r"[\x00-\x1f\x7f-\x9f\u2028\u2029\u202a-\u202e\u2066-\u2069]")


def assert_inert(markdown: str) -> str:
    """The HTML a browser gets from `markdown` has no element but text formatting and no
    attribute but the legend's colours; returns its visible text."""
    rendered = _MARKDOWN.render(markdown)
    tags = re.findall(r"<\s*/?\s*([a-zA-Z][\w-]*)([^>]*)>", rendered)
    assert {name.lower() for name, _ in tags} <= {"p", "strong", "em", "br", "span"}, (markdown, rendered)
    assert all(re.fullmatch(r'(\s+style="color:rgb\(\d+, \d+, \d+\)")?\s*/?', attrs) for _, attrs in tags), rendered
    return html.unescape(re.sub(r"<[^>]*>", "", rendered))


def test_markdown_escaping_shows_text_and_never_markup() -> None:
    for value in HOSTILE:
        shown = assert_inert(to_markdown(value))
        # nothing lost either: the text reads as it was named (control characters as spaces)
        assert shown.strip() == _CONTROL.sub(" ", value).strip(), (value, shown)
        plain = to_plain(value)
        assert not set(plain) & set("<>") and not _CONTROL.search(plain), plain
        assert plain.replace("‹", "<").replace("›", ">") == _CONTROL.sub(" ", value)
    # our own markdown stays markdown; what is formatted into it is escaped
    md = Markdown("**Run #{}** · {} · {:.3f} mm").format(7, IFRAME, 0.12345)
    assert isinstance(md, Markdown) and to_markdown(md) == md
    assert _MARKDOWN.render(md).startswith("<p><strong>Run #7</strong>")
    assert assert_inert(md) == f"Run #7 · {IFRAME} · 0.123 mm\n"
    assert assert_inert(Markdown("{}").format(Markdown("*ours*"))) == "ours\n"
    assert assert_inert(viewer_gui.LEGEND).startswith("■ calibrated arm")   # its colour spans are ours


def test_viewer_shows_hostile_names_as_text(viewer_client: TestClient, monkeypatch: pytest.MonkeyPatch) -> None:
    poses = [JS_LINK, IMG, *(f"V{i}" for i in range(10))]
    runs = _seed_runs(viewer_client, robot_name=IFRAME, campaign_name=IMG, pose_ids=poses)
    viewer: ViewerHandle = viewer_client.app.state.viewer
    labels = viewer.refresh_runs()
    view = viewer.select_run(runs["full"])
    assert view.nominal.name == IFRAME and set(view.pose_ids) == set(poses)   # the payloads did reach the viewer
    with _tabs(viewer, 1) as (tab,):
        _hostile_names_in_a_tab(viewer, tab, view, labels, runs, monkeypatch)


def _hostile_names_in_a_tab(viewer, tab, view, labels, runs, monkeypatch) -> None:
    shown = assert_inert(tab.gui.info.content)
    assert f"Run #{runs['full']}" in shown and IFRAME in shown                # as text, as named
    texts = [*tab.gui.run.options, tab.gui.run.value, *tab.gui.pose.options, *labels]
    assert not [t for t in texts if set(t) & set("<>")], texts
    assert any("‹iframe srcdoc=" in t for t in tab.gui.run.options)
    assert IFRAME not in tab.gui.scale.content and IMG not in tab.gui.scale.content   # numbers only
    assert_inert(tab.gui.pose_info.content)
    # a pose chosen by the name the dropdown shows still puts both arms there
    tab.gui.pose.value = to_plain(IMG)
    viewer.wait_idle()
    np.testing.assert_allclose(tab.joints, view.q[view.pose_ids.index(IMG)], rtol=0, atol=1e-12)

    # an error message quoting user text goes through the same root
    def broken(_session, run_id: int):
        raise ValueError(f"run {run_id}: robot {IFRAME} has {JS_LINK}")

    monkeypatch.setattr(viewer_server, "load_run_view", broken)
    tab.gui.run.value = next(lbl for lbl, rid in labels.items() if rid == runs["frames"])
    viewer.wait_idle()
    shown = assert_inert(tab.gui.info.content)
    assert "could not be shown" in shown and IFRAME in shown and JS_LINK in shown


def _http(port: int, path: str = "/", **headers: str) -> tuple[int, dict[str, str], bytes]:
    """GET `path` on 127.0.0.1:`port` with exactly these headers (`Host` too, when given)."""
    conn = http.client.HTTPConnection("127.0.0.1", port, timeout=10)
    try:
        conn.request("GET", path, headers={k.replace("_", "-"): v for k, v in headers.items()})
        r = conn.getresponse()
        return r.status, {k.lower(): v for k, v in r.getheaders()}, (r.read() if r.status != 101 else b"")
    finally:
        conn.close()


def _upgrade_headers() -> dict[str, str]:
    return {"Upgrade": "websocket", "Connection": "Upgrade", "Sec_WebSocket_Version": "13",
            "Sec_WebSocket_Key": base64.b64encode(os.urandom(16)).decode(),
            "Sec_WebSocket_Protocol": f"viser-v{viser.__version__}"}


def _ws(port: int, **kw):
    """viser's websocket on 127.0.0.1:`port`, as its client opens it."""
    return websockets.sync.client.connect(f"ws://127.0.0.1:{port}/", subprotocols=[f"viser-v{viser.__version__}"],
                                          proxy=None, max_size=None, open_timeout=10, **kw)


def _refused(port: int, **kw) -> int:
    with pytest.raises(InvalidStatus) as refused:
        _ws(port, **kw).close()
    return refused.value.response.status_code


def test_viewer_refuses_other_sites_and_host_names(viewer_client: TestClient) -> None:
    port = viewer_client.app.state.viewer.port
    # a page of another site (or a sandboxed one) may not open the viewer's websocket
    assert _refused(port, origin="http://evil.example") == 403
    assert _refused(port, origin=f"http://evil.example:{port}") == 403
    assert _refused(port, origin="null") == 403
    for origin in (f"http://127.0.0.1:{port}", f"http://localhost:{port}", None):   # its own page; a script
        with _ws(port, origin=origin) as ws:
            assert ws.subprotocol == f"viser-v{viser.__version__}"
    # DNS rebinding: evil.example re-pointed at 127.0.0.1 reaches the port with its own name
    for host in ("evil.example", f"evil.example:{port}"):
        assert _http(port, Host=host)[0] == 403
        assert _http(port, Host=host, **_upgrade_headers())[0] == 403
    assert _http(port, Host=f"127.0.0.1:{port}", **_upgrade_headers())[0] == 101
    for host in (f"127.0.0.1:{port}", "localhost", f"[::1]:{port}"):
        status, _headers, body = _http(port, Host=host)
        assert status == 200 and b"<html" in body.lower(), host


def test_viewer_guard_needs_the_token_off_loopback(tmp_path: Path) -> None:
    exposed = ViewerGuard.from_settings(make_settings(tmp_path, host="0.0.0.0", api_token="s3cret"))
    assert exposed.token == "s3cret"
    for host in ("127.0.0.1", "localhost", "::1"):
        assert ViewerGuard.from_settings(make_settings(tmp_path, host=host, api_token="s3cret")).token is None
    assert ViewerGuard.from_settings(make_settings(tmp_path, host="0.0.0.0")).token is None
    here = {"Host": "127.0.0.1:8080"}
    cookie = exposed.cookie_value
    assert cookie and "s3cret" not in cookie
    assert exposed.check("/", here).status == 401
    assert exposed.check("/?token=wrong", here).status == 401
    assert exposed.check("/", {**here, "Authorization": "Bearer wrong"}).status == 401
    assert exposed.check("/", {**here, "Cookie": f"{COOKIE_NAME}=s3cret"}).status == 401   # the cookie is not the token
    assert exposed.check("/?token=s3cret", here) is None
    assert exposed.check("/", {**here, "Authorization": "Bearer s3cret"}) is None
    assert exposed.check("/", {**here, "Cookie": f"a=b; {COOKIE_NAME}={cookie}"}) is None
    assert exposed.check("/?token=s3cret", {"Host": "evil.example"}).status == 403   # the token is no Host pass
    assert exposed.check("/?token=s3cret", {}).status == 400


def test_viewer_asks_for_the_token_over_http_and_websocket(client: TestClient, tmp_path: Path) -> None:
    # bound to 127.0.0.1 here: the guard that a non-loopback bind with a token gets is given explicitly
    settings = make_settings(tmp_path, viewer=True, viewer_port=0, api_token="s3cret")
    guard = ViewerGuard(allowed_hosts=settings.resolved_allowed_hosts(), token="s3cret")
    viewer = start_viewer(settings=settings, factory=client.app.state.session_factory, guard=guard)
    assert viewer is not None and viewer.token_required
    try:
        port = viewer.port
        status, _, body = _http(port, Host=f"127.0.0.1:{port}")
        assert status == 401 and b"?token=" in body
        assert _http(port, "/?token=wrong", Host=f"127.0.0.1:{port}")[0] == 401
        status, headers, body = _http(port, "/?token=s3cret", Host=f"127.0.0.1:{port}")
        assert status == 200 and b"<html" in body.lower()
        cookie = headers["set-cookie"]
        assert cookie.startswith(f"{COOKIE_NAME}=") and "s3cret" not in cookie
        assert "HttpOnly" in cookie and "SameSite=Strict" in cookie and "Path=/" in cookie
        pair = cookie.split(";")[0]
        assert _http(port, Host=f"127.0.0.1:{port}", Cookie=pair)[0] == 200     # the page's next requests
        # viser's client drops the page's query from its websocket address: the cookie carries it
        assert _refused(port, origin=f"http://127.0.0.1:{port}") == 401
        with _ws(port, origin=f"http://127.0.0.1:{port}", additional_headers={"Cookie": pair}):
            pass
        with _ws(port, additional_headers={"Authorization": "Bearer s3cret"}):
            pass
        assert _refused(port, origin="http://evil.example", additional_headers={"Cookie": pair}) == 403
    finally:
        viewer.stop()


def test_viewer_guard_is_pinned_to_viser_and_fails_closed(client: TestClient, tmp_path: Path,
                                                       monkeypatch: pytest.MonkeyPatch,
                                                       caplog: pytest.LogCaptureFixture) -> None:
    from viser.infra import _infra

    # what the guard relies on: viser's server passes its own request handler to this call
    assert viser.__version__ == VISER_VERSION
    source = inspect.getsource(_infra.WebsockServer._background_worker)
    assert "websockets.asyncio.server.serve(" in source and "process_request=" in source
    # a viser that starts its server some other way gets no viewer, not an unguarded one
    caplog.set_level(logging.ERROR, logger="robocal.viewer")
    monkeypatch.setattr(viewer_guard, "is_viser_handler", lambda _handler: False)
    settings = make_settings(tmp_path, viewer=True, viewer_port=0)
    assert start_viewer(settings=settings, factory=client.app.state.session_factory) is None
    assert "access checks" in caplog.text


def test_api_viewer_selection_needs_the_token(tmp_path: Path) -> None:
    good = {"Authorization": "Bearer s3cret"}
    app = create_app(make_settings(tmp_path, viewer=True, viewer_port=_free_port(), api_token="s3cret"))
    with TestClient(app, base_url="http://127.0.0.1") as c:
        runs = _seed_runs(c, headers=good)
        viewer: ViewerHandle = c.app.state.viewer
        r = c.post("/api/viewer", json={"run_id": runs["frames"]}, headers=good)
        assert r.status_code == 200 and r.json()["run_id"] == runs["frames"], r.text
        for headers in ({}, {"Authorization": "Bearer wrong"}):
            r = c.post("/api/viewer", json={"run_id": runs["full"]}, headers=headers)
            assert r.status_code == 401 and r.headers["www-authenticate"] == "Bearer", r.text
        viewer.wait_idle()
        assert viewer.run is not None and viewer.run.run_id == runs["frames"]   # every tab still shows that run
        r = c.get("/api/viewer")                                                 # the address alone is a read
        assert r.status_code == 200 and r.json()["run_id"] is None and r.json()["token_required"] is False
        r = c.post("/api/viewer", json={"run_id": runs["full"]}, headers=good)
        assert r.status_code == 200 and viewer.run.run_id == runs["full"]


def test_serve_warns_that_the_viewer_port_is_exposed(tmp_path: Path) -> None:
    from robocal_workbench.backend.cli import exposure_warnings

    assert exposure_warnings(make_settings(tmp_path, host="127.0.0.1", viewer=True)) == []
    open_ = " ".join(exposure_warnings(make_settings(tmp_path, host="0.0.0.0", port=8000, viewer=True,
                                                     viewer_port=8081)))
    assert "ROBOCAL_API_TOKEN" in open_ and "8000" in open_ and "3D viewer" in open_ and "8081" in open_
    token = " ".join(exposure_warnings(make_settings(tmp_path, host="0.0.0.0", viewer=True, viewer_port=8081,
                                                     api_token="t")))
    assert "8081" in token and "?token=" in token
    assert exposure_warnings(make_settings(tmp_path, host="0.0.0.0", viewer=False, api_token="t")) == []
