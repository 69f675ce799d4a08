"""The Diablo URDF and its visual meshes: loading, masses, kinematics, MuJoCo import."""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET

import mujoco
import numpy as np
import pytest
import trimesh
import yourdfpy

from app.model import dimensions as D
from app.model.urdf import ASSETS, URDF_PATH, build_urdf

# DESIGN.md section 2.
TABLE_MASSES = {
    "base_link": 11.639,
    "hip_housing_left": 1.3837,
    "hip_housing_right": 1.3837,
    "thigh_left": 0.10382,
    "thigh_right": 0.10382,
    "shank_left": 0.18218,
    "shank_right": 0.18218,
    "wheel_left": 2.9494,
    "wheel_right": 2.9494,
}
DESIGN_TOTAL_MASS = 20.9
SIDES = ("left", "right")


@pytest.fixture(scope="module")
def robot() -> yourdfpy.URDF:
    return yourdfpy.URDF.load(str(URDF_PATH), build_scene_graph=True, load_meshes=True)


def _mesh_files() -> list[str]:
    root = ET.parse(URDF_PATH).getroot()
    return [m.get("filename") for m in root.iter("mesh")]


def _leg_cfg(robot: yourdfpy.URDF, length: float) -> dict[str, float]:
    j1 = D.hip_angle_for_leg(length)
    cfg = {name: 0.0 for name in robot.actuated_joint_names}
    for side in SIDES:
        cfg[f"hip_{side}"] = j1
        cfg[f"knee_{side}"] = -2 * j1
    return cfg


def test_urdf_file_is_up_to_date():
    assert URDF_PATH.read_text() == build_urdf()


def test_mesh_files_exist_and_load():
    files = _mesh_files()
    assert files
    total = 0
    for name in set(files):
        path = ASSETS / name
        assert path.is_file(), path
        mesh = trimesh.load(path, force="mesh")
        assert len(mesh.faces) > 0, name
        assert mesh.is_watertight, name
        total += path.stat().st_size
    assert total < 1_000_000


def test_loads_in_yourdfpy_with_meshes_and_colours(robot):
    root = ET.parse(URDF_PATH).getroot()
    materials = {
        m.get("name"): [float(c) for c in m.find("color").get("rgba").split()]
        for m in root.findall("material")
    }
    visuals = [v for link in robot.robot.links for v in link.visuals]
    assert len(robot.scene.geometry) == len(visuals)
    link_names = set(robot.link_map)
    for visual in visuals:
        assert visual.name not in link_names  # ViserUrdf needs distinct node names
        geom = robot.scene.geometry[visual.name]
        expected = np.round(255 * np.array(materials[visual.material.name])).astype(int)
        assert np.all(np.abs(geom.visual.face_colors.astype(int) - expected) <= 1), visual.name


def test_total_mass(robot):
    total = sum(link.inertial.mass for link in robot.robot.links if link.inertial)
    assert total == pytest.approx(D.TOTAL_MASS, rel=1e-6)
    assert total == pytest.approx(DESIGN_TOTAL_MASS, rel=0.01)


def test_link_masses(robot):
    for name, mass in TABLE_MASSES.items():
        assert robot.link_map[name].inertial.mass == pytest.approx(mass, rel=0.01), name


@pytest.mark.parametrize("length", [D.LEG_MID, D.LEG_MAX])
def test_wheel_under_hip(robot, length):
    robot.update_cfg(_leg_cfg(robot, length))
    wheels = {}
    for side in SIDES:
        hip = robot.get_transform(f"thigh_{side}", "base_link")[:3, 3]
        wheel = robot.get_transform(f"wheel_{side}", "base_link")[:3, 3]
        assert abs(wheel[0] - hip[0]) < 1e-6
        assert wheel[2] - hip[2] == pytest.approx(-length, abs=1e-9)
        wheels[side] = wheel
    assert wheels["left"][1] - wheels["right"][1] == pytest.approx(D.TRACK_WIDTH, abs=1e-9)
    assert wheels["left"][2] == pytest.approx(wheels["right"][2], abs=1e-12)


def test_joint_limits_admit_both_heights(robot):
    for length in (D.LEG_MID, D.LEG_MAX):
        j1 = D.hip_angle_for_leg(length)
        for side in SIDES:
            hip = robot.joint_map[f"hip_{side}"].limit
            knee = robot.joint_map[f"knee_{side}"].limit
            assert hip.lower <= j1 <= hip.upper, (length, side)
            assert knee.lower <= -2 * j1 <= knee.upper, (length, side)
            assert math.isclose(D.leg_length_for_hip(j1), length)


def test_mujoco_compiles_urdf():
    model = mujoco.MjModel.from_xml_path(str(URDF_PATH))
    # MuJoCo's URDF import discards visuals by default, so no mesh is loaded, and it fuses the
    # base (no joint to the world yet) and its fixed children into the world body.
    assert model.nmesh == 0
    for name in ("thigh_left", "shank_right", "wheel_left"):
        assert model.body(name).mass[0] == pytest.approx(TABLE_MASSES[name], rel=0.01)


def _mujoco_floating(fusestatic: bool) -> mujoco.MjModel:
    spec = mujoco.MjSpec.from_file(str(URDF_PATH))
    spec.compiler.fusestatic = fusestatic
    spec.body("base_link").add_freejoint()
    return spec.compile()


def test_mujoco_body_masses():
    model = _mujoco_floating(fusestatic=False)
    for name, mass in TABLE_MASSES.items():
        assert model.body(name).mass[0] == pytest.approx(mass, rel=0.01), name
    assert model.body_mass.sum() == pytest.approx(D.TOTAL_MASS, rel=1e-6)

    fused = _mujoco_floating(fusestatic=True)
    carried = D.BASE_MASS + 2 * D.HIP_HOUSING_MASS + 2 * D.BAR_MASS
    assert fused.body("base_link").mass[0] == pytest.approx(carried, rel=1e-6)
    assert fused.body_mass.sum() == pytest.approx(D.TOTAL_MASS, rel=1e-6)


def test_mujoco_loads_visual_meshes():
    # With visuals kept, MuJoCo resolves "meshes/x.stl" against the URDF's directory (here
    # given as meshdir since the XML comes from a string).
    xml = URDF_PATH.read_text().replace(
        '<robot name="diablo">',
        f'<robot name="diablo"><mujoco><compiler discardvisual="false" meshdir="{ASSETS}"/>'
        "</mujoco>",
        1,
    )
    model = mujoco.MjSpec.from_string(xml).compile()
    assert model.nmesh == len(set(_mesh_files()))
