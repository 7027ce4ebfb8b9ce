"""The 3D view draws each leg's URDF where the URDF's own forward kinematics puts it.

The scene is drawn with viser's shapes and posed by one quaternion per joint
(server/viewer/scene.py, LegView); yourdfpy, an independent URDF library, is the reference.
"""

from __future__ import annotations

import io
import threading
import time
from collections.abc import Iterator

import numpy as np
import pytest
import viser.transforms as tf
import yourdfpy

from exocore.session import SessionConfig
from exocore.validation import ConfigError
from server.viewer.scene import GHOST_RGBA, LEG_OFFSET_Y, SessionScene, _parse_urdf
from server.viewer.urdf import session_urdfs

CONFIGS = {
    "acl": SessionConfig(routine="acl", controller="thosmc", legs="right"),
    "gait_both": SessionConfig(routine="gait", controller="antsmc", legs="both"),
}


@pytest.fixture(params=sorted(CONFIGS))
def drawn(request: pytest.FixtureRequest) -> Iterator[tuple[SessionScene, dict[str, str]]]:
    urdfs = session_urdfs(CONFIGS[request.param])
    scene = SessionScene(urdfs)
    try:
        yield scene, urdfs
    finally:
        scene.close()


def _pose_of(chain: tuple, leg: str) -> np.ndarray:
    """World pose (4×4) of the end of a chain of frame handles under the leg's root."""
    pose = tf.SE3.from_rotation_and_translation(tf.SO3.identity(),
                                                np.array([0.0, LEG_OFFSET_Y[leg], 0.0]))
    for handle in chain:
        pose = pose @ tf.SE3.from_rotation_and_translation(tf.SO3(np.asarray(handle.wxyz)),
                                                           np.asarray(handle.position))
    return pose.as_matrix()


def test_every_link_is_where_the_urdfs_forward_kinematics_puts_it(drawn) -> None:
    scene, urdfs = drawn
    rng = np.random.default_rng(7)
    for _ in range(5):
        q = {leg: rng.uniform(-1.5, 1.5, 2) for leg in scene.legs}
        q_ref = {leg: rng.uniform(-1.5, 1.5, 2) for leg in scene.legs}
        scene.show(q, q_ref)
        for leg, view in scene.legs.items():
            robot = yourdfpy.URDF.load(io.StringIO(urdfs[leg]))
            assert view.joint_names == tuple(robot.actuated_joint_names)
            for model, angles in ((view.measured, q[leg]), (view.desired, q_ref[leg])):
                robot.update_cfg(angles)
                for link in robot.link_map:
                    expected = np.array(robot.get_transform(link, "world"))
                    expected[1, 3] += LEG_OFFSET_Y[leg]
                    np.testing.assert_allclose(_pose_of(model.chains[link], leg), expected,
                                               atol=1e-9)


def test_the_measured_leg_has_the_urdfs_colours_and_the_ghost_is_translucent(drawn) -> None:
    scene, urdfs = drawn
    for leg, view in scene.legs.items():
        _, visuals = _parse_urdf(urdfs[leg])
        assert len(view.measured.shapes) == len(visuals) == len(view.desired.shapes) == 3
        for shape, visual in zip(view.measured.shapes, visuals, strict=True):
            assert tuple(shape.color) == tuple(round(255 * c) for c in visual.rgba[:3])
            assert shape.opacity is None
        for shape in view.desired.shapes:
            assert tuple(shape.color) == tuple(round(255 * c) for c in GHOST_RGBA[:3])
            assert shape.opacity == pytest.approx(GHOST_RGBA[3])


def test_an_axis_that_is_not_unit_length_turns_the_link_the_same(drawn) -> None:
    """URDF axes should be unit vectors; a longer one is normalised, not a scaled quaternion."""
    scene, urdfs = drawn
    leg = next(iter(scene.legs))
    text = urdfs[leg].replace('xyz="0 -1 0"', 'xyz="0 -2.5 0"')
    assert text != urdfs[leg]
    other = SessionScene({leg: text})
    try:
        q = {leg: np.array([0.7, -1.1])}
        other.show(q, q)
        scene.show({k: np.array([0.7, -1.1]) for k in scene.legs},
                   {k: np.array([0.7, -1.1]) for k in scene.legs})
        for mine, theirs in zip(other.legs[leg].measured.turning,
                                scene.legs[leg].measured.turning, strict=True):
            np.testing.assert_allclose(mine.wxyz, theirs.wxyz, atol=1e-12)
            assert np.linalg.norm(mine.wxyz) == pytest.approx(1.0)
    finally:
        other.close()


def test_a_pose_needs_one_angle_per_joint(drawn) -> None:
    scene, _ = drawn
    with pytest.raises(ValueError):
        scene.show({leg: np.zeros(3) for leg in scene.legs},
                   {leg: np.zeros(2) for leg in scene.legs})


@pytest.mark.parametrize(("urdf", "names"), [
    ('<robot name="r"><link name="world"/><link name="a"><visual><geometry>'
     '<sphere radius="0.1"/></geometry></visual></link></robot>', "urdf"),
    ('<robot name="r"><link name="world"/><link name="a"/><joint name="j" type="prismatic">'
     '<parent link="world"/><child link="a"/></joint></robot>', "urdf"),
    ('<robot name="r"><link name="world"/><link name="a"/><link name="b"/>'
     '<joint name="j" type="fixed"><parent link="b"/><child link="a"/></joint></robot>',
     "urdf"),
    ("<robot", "urdf"),
    ('<robot name="r"><link name="world"/><link name="a"/><joint name="j" type="revolute">'
     '<axis xyz="0 0 0"/><parent link="world"/><child link="a"/></joint></robot>', "urdf"),
    ('<robot name="r"><link name="world"/><link name="a"/><joint name="j" type="fixed">'
     '<origin xyz="0 nan-ish 0"/><parent link="world"/><child link="a"/></joint></robot>',
     "urdf"),
    ('<robot name="r"><link name="world"/><link name="a"/><joint name="j" type="fixed">'
     '<child link="a"/></joint></robot>', "urdf"),
])
def test_a_urdf_the_view_cannot_draw_is_refused_by_name(urdf: str, names: str) -> None:
    before = threading.active_count()
    with pytest.raises(ConfigError) as err:
        SessionScene({"right": urdf}).close()
    assert err.value.field == names
    # and no viser server is left running behind the refusal
    deadline = time.monotonic() + 5.0
    while threading.active_count() > before and time.monotonic() < deadline:
        time.sleep(0.05)
    assert threading.active_count() <= before


def test_what_is_drawn_reads_back_the_angles_posed_and_the_samples_time(drawn) -> None:
    """``drawn()`` reads each joint's angle back from its frame's orientation (what viser
    sends its clients), measured and ghost apart, with the session time of the sample."""
    scene, _ = drawn
    rng = np.random.default_rng(11)
    assert all(leg["t"] is None for leg in scene.drawn().values())
    for k in range(5):
        q = {leg: rng.uniform(-3.0, 3.0, 2) for leg in scene.legs}
        q_ref = {leg: rng.uniform(-3.0, 3.0, 2) for leg in scene.legs}
        t = {leg: 0.5 * k + 0.001 * n for n, leg in enumerate(scene.legs)}
        scene.show(q, q_ref, t)
        got = scene.drawn()
        assert set(got) == set(scene.legs)
        for leg, view in scene.legs.items():
            assert got[leg]["joints"] == list(view.joint_names)
            assert got[leg]["t"] == t[leg]
            np.testing.assert_allclose(got[leg]["q"], q[leg], atol=1e-12)
            np.testing.assert_allclose(got[leg]["q_ref"], q_ref[leg], atol=1e-12)
    scene.show(q, q_ref)  # no time given: none is claimed
    assert all(leg["t"] is None for leg in scene.drawn().values())
