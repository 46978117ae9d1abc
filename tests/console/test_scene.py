"""Scene building and drawing on a real viser server, without a browser."""

from __future__ import annotations

import dataclasses
import json
import math
import re
import socket
from collections.abc import Iterator

import numpy as np
import pytest
import viser
from conftest import snapshot as wait_snapshot

from console import scene as S
from console.legend import legend_html
from console.scene import (
    TankScene,
    fish_outline,
    label_text,
    sample_path,
    shown_text,
    top_view,
)
from console.session import Session
from console.snapshot import Snapshot
from core.config import Config
from core.decision import Role
from core.geometry import LEFT, RIGHT, Pose, comfortable_circle, csc_path, wrap_angle
from trials.palette import css_hex, legend_entries

CONFIG = Config.default()


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@pytest.fixture(scope="module")
def server() -> Iterator[viser.ViserServer]:
    srv = viser.ViserServer(host="127.0.0.1", port=_free_port(), verbose=False)
    yield srv
    srv.stop()


@pytest.fixture(scope="module")
def snapshot() -> Snapshot:
    s = Session(CONFIG)
    s.start()
    try:
        return wait_snapshot(s, lambda snap: snap.decision is not None, "the first decision")
    finally:
        s.close()


@pytest.fixture(scope="module")
def tank(server: viser.ViserServer) -> TankScene:
    return TankScene(server, CONFIG)


def node_names(server: viser.ViserServer) -> set[str]:
    return set(server.scene._handle_from_node_name)  # noqa: SLF001 (test introspection)


def test_every_named_node_exists(server: viser.ViserServer, tank: TankScene) -> None:
    names = node_names(server)
    required = {
        S.TANK,
        S.TANK_WATER,
        S.TANK_WALLS,
        S.TANK_GRID,
        S.GOAL,
        S.GOAL_RADIUS,
        S.BOX,
        S.BOX_HEADING,
        *S.FISH,
        *S.FISH_HEAD,
        *S.LABELS,
        S.LABEL_BOX,
        *S.TRAILS,
        S.TRAIL_BOX,
        S.SHOWN,
    }
    for layer_nodes in S.LAYERS.values():
        required.update(layer_nodes)
    missing = required - names
    assert not missing, missing
    assert all(n.startswith("/cca/") for n in S.LAYERS["regions"] + S.LAYERS["circles"])
    assert tank.goal.name == S.GOAL and tank.box.name == S.BOX
    assert [f.name for f in tank.fish] == list(S.FISH)


def test_draw_places_bodies_and_overlays_from_the_snapshot(
    tank: TankScene, snapshot: Snapshot
) -> None:
    assert tank.draw(snapshot) is True
    assert tank.draw(snapshot) is False  # same snapshot: nothing sent
    box = snapshot.box_pose
    assert box is not None
    np.testing.assert_allclose(tank.box.position[:2], box.xy, atol=1e-3)
    assert tank.box.visible
    w, _x, _y, z = tank.box.wxyz
    assert 2 * math.atan2(z, w) == pytest.approx(box.heading, abs=0.01)
    d = snapshot.decision
    assert d is not None and d.sides is not None
    for i, pose in enumerate(snapshot.fish_poses):
        assert pose is not None
        np.testing.assert_allclose(tank.fish[i].position[:2], pose.xy, atol=1e-3)
        f = next(f for f in d.fish if f.index == i)
        text = tank._label[i].text  # noqa: SLF001
        assert f.role.value in text and f.situation.value in text and f"Fish {i}" in text
        path = tank._path[i]  # noqa: SLF001
        if f.path is not None:
            assert path.visible
            np.testing.assert_allclose(path.points[0, 0, :2], f.path.start.xy, atol=1e-4)
            np.testing.assert_allclose(path.points[-1, 1, :2], f.path.end.xy, atol=1e-4)
        comf = tank._comfortable[i].points  # noqa: SLF001
        c0 = f.comfortable[0]
        r = np.hypot(comf[: S._CIRCLE_SEGS, 0, 0] - c0.cx, comf[: S._CIRCLE_SEGS, 0, 1] - c0.cy)  # noqa: SLF001
        np.testing.assert_allclose(r, c0.radius, rtol=1e-5)
    for side in d.sides:
        frame = tank._side_frame[side.role]  # noqa: SLF001
        np.testing.assert_allclose(frame.position[:2], side.point.xy, atol=1e-6)
        assert tank._region[side.role].scale == pytest.approx(side.region_radius)  # noqa: SLF001
        for h, c in zip(tank._forbidden[side.role], side.forbidden, strict=True):  # noqa: SLF001
            u, v = side.point.to_local(c.cx, c.cy)
            np.testing.assert_allclose(h.position[:2], (u, v), atol=1e-5)
            assert h.scale == pytest.approx(c.radius)
    assert "to goal" in tank._label_box.text  # noqa: SLF001
    # the box's arrow shows the pushing heading (the paper layout: the box's right long
    # side is pushed, a quarter turn from its own heading)
    assert d.box is not None
    w, _x, _y, z = tank.box_heading.wxyz
    pushed = wrap_angle(d.box.heading - box.heading)
    assert abs(pushed) == pytest.approx(math.pi / 2, abs=0.05)
    assert wrap_angle(2 * math.atan2(z, w) - pushed) == pytest.approx(0.0, abs=0.05)


def test_the_shown_label_is_the_last_thing_a_frame_sends(
    server: viser.ViserServer, tank: TankScene, snapshot: Snapshot
) -> None:
    """``/shown`` names the snapshot drawn, and is queued after every node update of the
    frame (a page that has it has the frame): the state browser tests wait on."""
    buffer = server._websock_server.get_message_buffer()  # noqa: SLF001 (what is sent)
    moved = snapshot.box_pose
    assert moved is not None
    frame = dataclasses.replace(
        snapshot,
        seq=snapshot.seq + 1000,
        truth=(dataclasses.replace(moved, x=moved.x + 0.3), *(snapshot.truth or ())[1:]),
    )
    before = buffer.message_counter
    assert tank.draw(frame) is True
    with buffer.buffer_lock:
        sent = [m for i, m in sorted(buffer.message_from_id.items()) if i >= before]
    assert sent, "the frame sent nothing"
    last = sent[-1]
    assert type(last).__name__ == "SceneNodeUpdateMessage" and last.name == S.SHOWN
    assert last.updates == {"text": shown_text(frame)}
    assert any(getattr(m, "name", None) == S.BOX for m in sent[:-1])  # the box moved before
    shown = json.loads(tank._shown.text)  # noqa: SLF001
    assert shown == {
        "seq": frame.seq,
        "ticks": frame.ticks,
        "time_s": frame.time_s,
        "state": frame.state.value,
    }
    assert not tank._shown.visible  # noqa: SLF001 (never seen by an operator)
    assert json.loads(shown_text(None))["seq"] == -1


def test_sample_path_keeps_its_ends_and_length() -> None:
    rc = CONFIG.comfortable_radius
    start = Pose(0.5, 0.4, 0.3)
    end = Pose(2.0, 1.2, math.pi / 2)
    for first, last in ((LEFT, RIGHT), (RIGHT, RIGHT), (LEFT, LEFT), (RIGHT, LEFT)):
        path = csc_path(
            start,
            comfortable_circle(start, rc, first),
            comfortable_circle(end, rc, last),
            end,
        )
        if path is None:
            continue
        pts = sample_path(path, 160)
        assert pts.shape == (161, 2)  # fixed count, whatever the path
        np.testing.assert_allclose(pts[0], start.xy, atol=1e-9)
        np.testing.assert_allclose(pts[-1], end.xy, atol=1e-6)
        polyline = float(np.sum(np.hypot(*np.diff(pts, axis=0).T)))
        assert polyline == pytest.approx(path.length, rel=5e-3)


@pytest.mark.parametrize("aspect", [0.45, 0.8, 1.0, 1.6, 3.0])
def test_top_view_fits_the_tank_in_any_canvas(aspect: float) -> None:
    (px, py, pz), (lx, ly, lz), fov = top_view(aspect, CONFIG)
    assert (px, py) == (lx, ly) == (CONFIG.tank.length_m / 2, CONFIG.tank.width_m / 2)
    assert lz == 0.0 and pz > 5.0
    half_h = pz * math.tan(fov / 2)
    half_w = half_h * aspect
    assert half_w >= CONFIG.tank.length_m / 2 and half_h >= CONFIG.tank.width_m / 2
    # tight in one direction (margin 0.15 m), so the tank fills the canvas
    assert min(half_w - CONFIG.tank.length_m / 2, half_h - CONFIG.tank.width_m / 2) == (
        pytest.approx(0.15)
    )


def test_fish_outline_is_a_fish_of_the_configured_size() -> None:
    body, tail, head = fish_outline(0.30, 0.05)
    for part in (body, tail, head):
        assert part[:, 0].max() <= 1e-12 and part[:, 0].min() >= -0.30 - 1e-12
    assert body[:, 0].max() == pytest.approx(0.0)  # the head point is the origin
    assert np.abs(body[:, 1]).max() == pytest.approx(0.025, rel=1e-6)
    assert tail[:, 0].min() == pytest.approx(-0.30)
    assert np.abs(head[:, 0]).max() < 0.1


def test_label_text_carries_role_and_situation(snapshot: Snapshot) -> None:
    assert snapshot.decision is not None
    f = snapshot.decision.fish[0]
    assert label_text(0, f) == f"Fish 0 · {f.role.value} · {f.situation.value}"
    assert label_text(1, None) == "Fish 1"


def test_layers_name_nodes_that_partition_the_overlay() -> None:
    seen: set[str] = set()
    for nodes in S.LAYERS.values():
        assert not seen & set(nodes)
        seen.update(nodes)
    assert S.side_node(Role.LEFT, "fad") == "/cca/left/fad"
    assert S.path_node(1) == "/cca/fish1/path"
    assert S.comfortable_node(0) == "/cca/fish0/comfortable"
    assert set(S.LAYER_DEFAULTS_VISITOR) == set(S.LAYERS) == set(S.LAYER_DEFAULTS_OPERATOR)
    # a visitor comes to see the method: the geometry is shown to everyone at first
    assert all(S.LAYER_DEFAULTS_VISITOR.values()) and all(S.LAYER_DEFAULTS_OPERATOR.values())


def _distance(a: tuple[int, int, int], b: tuple[int, int, int]) -> float:
    return math.dist(a, b)


def test_no_colour_of_the_palette_means_two_things() -> None:
    pal = S.PALETTE
    meanings: dict[str, list[tuple[int, int, int]]] = {
        "fish 0": [pal.fish[0], pal.fish_dark[0]],
        "fish 1": [pal.fish[1], pal.fish_dark[1]],
        "Left": [pal.left],
        "Right": [pal.right],
        "goal": [pal.goal],
        "box": [pal.box],
        **{f"situation {s.value}": [rgb] for s, rgb in pal.situation},
    }
    names = list(meanings)
    for i, m in enumerate(names):
        for n in names[i + 1 :]:
            for a in meanings[m]:
                for b in meanings[n]:
                    assert _distance(a, b) > 55, f"{m} {a} and {n} {b} look alike"
    # the two confusions the console had: the goal and the SYN ring were the same green,
    # and the situation colours are none of a role's
    assert _distance(pal.goal, pal.of_situation(S.Situation.SYN)) > 55
    # every legend entry names its own marks; every colour drawn is in the legend
    entries = legend_entries()
    assert len({e.label for e in entries}) == len(entries)
    listed = {rgb for e in entries for rgb in e.colours}
    drawn = {
        *pal.fish, *pal.fish_dark, pal.left, pal.right, pal.goal,
        *(rgb for _s, rgb in pal.situation), pal.trail(0), pal.trail(1), pal.trail(None),
        pal.fad(Role.LEFT), pal.fad(Role.RIGHT),
    }  # fmt: skip
    assert drawn <= listed, drawn - listed


def test_legend_html_has_a_swatch_of_each_colour_and_every_label() -> None:
    text = legend_html()
    for e in legend_entries():
        assert f'data-label="{e.label}"' in text
        row = text.split(f'data-label="{e.label}"', 1)[1].split("bf-legend-row", 1)[0]
        colours = re.findall(r'data-colour="(#[0-9a-f]{6})"', row)
        assert colours == [css_hex(rgb) for rgb in e.colours], e.label
    for s in S.Situation:
        assert f"<b>{s.value}</b>" in text


def _colour(handle: viser.LineSegmentsHandle) -> tuple[int, ...]:
    """The (first) colour of a line-segments node."""
    return tuple(int(v) for v in np.asarray(handle.colors).reshape(-1, 3)[0])


def test_scene_draws_in_the_palette(tank: TankScene, snapshot: Snapshot) -> None:
    tank.draw(snapshot)
    d = snapshot.decision
    assert d is not None
    for f in d.fish:
        ring = tank._fish_ring[f.index]  # noqa: SLF001
        assert _colour(ring) == S.PALETTE.of_situation(f.situation)
    for role in (Role.LEFT, Role.RIGHT):
        assert _colour(tank._region[role]) == S.PALETTE.side(role)  # noqa: SLF001
        for h in tank._forbidden[role]:  # noqa: SLF001
            assert _colour(h) == S.PALETTE.side(role)
            # dashed: every second segment of the circle, so the gaps show
            assert h.points.shape[0] == S._CIRCLE_SEGS // 2  # noqa: SLF001
            assert not np.allclose(h.points[0, 1], h.points[1, 0])


def test_fast_pose_writes_match_the_public_setter(server: viser.ViserServer) -> None:
    a = server.scene.add_frame("/test/a", show_axes=False)
    b = server.scene.add_frame("/test/b", show_axes=False)
    for pos, q in (((1.0, 2.0, 0.5), (0.5, 0.5, 0.5, 0.5)), ((3.0, 0.1, 0.0), (1.0, 0, 0, 0))):
        a.position = pos
        a.wxyz = q
        S.write_pose(b, "position", pos)
        S.write_pose(b, "wxyz", q)
        np.testing.assert_array_equal(a.position, b.position)
        np.testing.assert_array_equal(a.wxyz, b.wxyz)

    class Plain:  # no viser internals: the public setter is used
        position = (0.0, 0.0, 0.0)

    p = Plain()
    S.write_pose(p, "position", (1.0, 2.0, 3.0))
    assert p.position == (1.0, 2.0, 3.0)
