"""Visual meshes of the Diablo, generated with trimesh from :mod:`app.model.dimensions`.

Each mesh is written in its URDF link frame (x forward, y left, z up; see
:mod:`app.model.urdf`) and is symmetric in y, so the left and right links share one file and
the lateral placement lives in the URDF visual origins. The meshes are binary STL: they carry
no colour; the URDF materials colour them. :mod:`app.model.scene` keeps the URDF visuals as
non-colliding mesh geoms of the MuJoCo model (coloured from the materials), and the browser
draws those geoms.

Run ``python -m app.model.meshes`` to write ``assets/diablo/meshes/*.stl`` and the URDF.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import trimesh
from shapely.geometry import Point, box

from app.model import dimensions as D
from app.model.urdf import ASSETS, LEG_PLATE_THICKNESS

MESH_DIR = ASSETS / "meshes"

ROT_Z_TO_Y = trimesh.transformations.rotation_matrix(-np.pi / 2, [1, 0, 0])  # z -> y
# (u, v, w) -> (w, u, v): a polygon drawn in (y, z), extruded along x.
UVW_TO_WUV = np.array([[0, 0, 1, 0], [1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 0, 1]], dtype=float)
# (u, v, w) -> (u, -w, v): a polygon drawn in (x, z), extruded along y.
UVW_TO_UWV = np.array([[1, 0, 0, 0], [0, 0, -1, 0], [0, 1, 0, 0], [0, 0, 0, 1]], dtype=float)


def _arc(cx: float, cy: float, r: float, a0: float, a1: float, n: int) -> list[tuple]:
    return [(cx + r * np.cos(a), cy + r * np.sin(a)) for a in np.linspace(a0, a1, n + 1)]


def _orient(mesh: trimesh.Trimesh) -> trimesh.Trimesh:
    """Merge duplicate vertices and make the faces point outward."""
    mesh.merge_vertices()
    mesh.update_faces(mesh.nondegenerate_faces())
    mesh.remove_unreferenced_vertices()
    if mesh.volume < 0:
        mesh.invert()
    return mesh


def _revolve_y(profile: list[tuple], sections: int) -> trimesh.Trimesh:
    """Revolve a (radius, y) profile about the y axis."""
    mesh = trimesh.creation.revolve(np.asarray(profile, dtype=float), sections=sections)
    mesh.apply_transform(ROT_Z_TO_Y)
    return _orient(mesh)


def _rounded_rect_profile(r0: float, r1: float, y0: float, y1: float, inner: float,
                          outer: float, n: int) -> list[tuple]:
    """Closed (radius, y) outline of a rectangle with rounded corners (inner at r0, outer at
    r1), counter-clockwise."""
    pts: list[tuple] = []
    pts += _arc(r0 + inner, y0 + inner, inner, np.pi, 1.5 * np.pi, max(2, n // 2))
    pts += _arc(r1 - outer, y0 + outer, outer, 1.5 * np.pi, 2 * np.pi, n)
    pts += _arc(r1 - outer, y1 - outer, outer, 0.0, 0.5 * np.pi, n)
    pts += _arc(r0 + inner, y1 - inner, inner, 0.5 * np.pi, np.pi, max(2, n // 2))
    pts.append(pts[0])
    return pts


def _rounded_box(extents, radius: float, center=(0.0, 0.0, 0.0), n: int = 4) -> trimesh.Trimesh:
    """Box with every edge rounded by ``radius``: the convex hull of eight corner spheres."""
    half = np.asarray(extents, dtype=float) / 2 - radius
    lat = np.linspace(-np.pi / 2, np.pi / 2, 2 * n + 1)
    lon = np.linspace(0, 2 * np.pi, 4 * n, endpoint=False)
    la, lo = np.meshgrid(lat, lon)
    sphere = radius * np.column_stack(
        [np.cos(la).ravel() * np.cos(lo).ravel(), np.cos(la).ravel() * np.sin(lo).ravel(),
         np.sin(la).ravel()]
    )
    corners = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)])
    points = np.concatenate([c * half + sphere for c in corners]) + np.asarray(center)
    return _orient(trimesh.convex.convex_hull(points))


def _plate(polygon, thickness: float, transform: np.ndarray, offset=(0.0, 0.0, 0.0)):
    mesh = trimesh.creation.extrude_polygon(polygon, thickness, mid_plane=True)
    mesh.apply_transform(transform)
    mesh.apply_translation(offset)
    return _orient(mesh)


# --- the parts ---------------------------------------------------------------------------

BODY_TOP = D.BASE_BOX_CENTER_Z + D.BASE_BOX[2] / 2
BODY_FRONT = D.BASE_BOX[0] / 2
BODY_FILLET = 0.024


def body() -> trimesh.Trimesh:
    """The torso: a rounded box filling the collision box."""
    return _rounded_box(D.BASE_BOX, BODY_FILLET, center=(0.0, 0.0, D.BASE_BOX_CENTER_Z))


def body_trim() -> trimesh.Trimesh:
    """Dark trim on the torso: a top plate under the cross bars and a front face panel."""
    top_x = D.BASE_BOX[0] - 2 * BODY_FILLET - 0.01
    top_y = D.BASE_BOX[1] - 2 * BODY_FILLET - 0.01
    top = box(-top_x / 2, -top_y / 2, top_x / 2, top_y / 2).buffer(0.008, quad_segs=3)
    top = _plate(top, 0.006, np.eye(4), offset=(0.0, 0.0, BODY_TOP - 0.0025))
    face_y = D.BASE_BOX[1] - 2 * BODY_FILLET - 0.03
    face_z = 0.105
    face_cz = D.BASE_BOX_CENTER_Z + 0.01
    face = box(-face_y / 2, -face_z / 2, face_y / 2, face_z / 2).buffer(0.012, quad_segs=3)
    face = _plate(face, 0.006, UVW_TO_WUV, offset=(BODY_FRONT - 0.0025, 0.0, face_cz))
    return trimesh.util.concatenate([top, face])


def body_eyes() -> trimesh.Trimesh:
    """Two accent 'eyes' on the front face panel, so front and back read apart."""
    eye = box(-0.018, -0.006, 0.018, 0.006).buffer(0.006, quad_segs=3)
    z = D.BASE_BOX_CENTER_Z + 0.03
    eyes = [
        _plate(eye, 0.004, UVW_TO_WUV, offset=(BODY_FRONT + 0.0015, y, z))
        for y in (-0.045, 0.045)
    ]
    return trimesh.util.concatenate(eyes)


def bar() -> trimesh.Trimesh:
    return _orient(trimesh.creation.box(extents=D.BAR_SIZE))


def hip_housing() -> trimesh.Trimesh:
    """Short fat motor housing along y, with rounded rims and a raised output flange."""
    r = D.HIP_HOUSING_RADIUS
    h = D.HIP_HOUSING_LENGTH / 2
    rim = 0.006
    flange = 0.6 * r
    prof = [(0.0, -h), (flange, -h), (flange + 0.002, -h + 0.003)]
    prof += _arc(r - rim, -h + 0.003 + rim, rim, 1.5 * np.pi, 2 * np.pi, 3)
    prof += _arc(r - rim, h - 0.003 - rim, rim, 0.0, 0.5 * np.pi, 3)
    prof += [(flange + 0.002, h - 0.003), (flange, h), (0.0, h)]
    return _revolve_y(prof, sections=48)


LEG_HIP_R = 0.019  # half width of the thigh at the hip
LEG_KNEE_R = 0.014  # half width of thigh and shank at the knee
LEG_WHEEL_R = 0.017  # half width of the shank at the wheel


def _leg_plate(r_top: float, r_bottom: float) -> trimesh.Trimesh:
    outline = Point(0, 0).buffer(r_top, quad_segs=6).union(
        Point(0, -D.LINK).buffer(r_bottom, quad_segs=6)
    ).convex_hull
    return _plate(outline, LEG_PLATE_THICKNESS, UVW_TO_UWV)


def thigh() -> trimesh.Trimesh:
    """Flat link from the hip (origin) straight down to the knee at z = -LINK."""
    return _leg_plate(LEG_HIP_R, LEG_KNEE_R)


def shank() -> trimesh.Trimesh:
    """Flat link from the knee (origin) straight down to the wheel axle at z = -LINK."""
    return _leg_plate(LEG_KNEE_R, LEG_WHEEL_R)


TYRE_INNER_R = 0.058
HUB_R = 0.061


def tyre() -> trimesh.Trimesh:
    """The tyre: a ring about y with a rounded tread, outer radius WHEEL_RADIUS."""
    hw = D.WHEEL_WIDTH / 2
    prof = _rounded_rect_profile(TYRE_INNER_R, D.WHEEL_RADIUS, -hw, hw, 0.003, 0.016, 5)
    return _revolve_y(prof, sections=56)


def hub() -> trimesh.Trimesh:
    """The wheel hub (motor): a disc about y inside the tyre, with a raised centre cap."""
    h = D.WHEEL_WIDTH / 2 - 0.001
    cap_r = 0.026
    prof = [(0.0, -h - 0.002), (cap_r, -h - 0.002), (cap_r + 0.003, -h), (HUB_R - 0.003, -h),
            (HUB_R, -h + 0.003), (HUB_R, h - 0.003), (HUB_R - 0.003, h), (cap_r + 0.003, h),
            (cap_r, h + 0.002), (0.0, h + 0.002)]
    return _revolve_y(prof, sections=48)


PARTS = {
    "body": body,
    "body_trim": body_trim,
    "body_eyes": body_eyes,
    "bar": bar,
    "hip_housing": hip_housing,
    "thigh": thigh,
    "shank": shank,
    "tyre": tyre,
    "hub": hub,
}


def build_meshes() -> dict[str, trimesh.Trimesh]:
    return {name: make() for name, make in PARTS.items()}


def write_meshes(directory: Path = MESH_DIR) -> list[Path]:
    directory.mkdir(parents=True, exist_ok=True)
    paths = []
    for name, mesh in build_meshes().items():
        path = directory / f"{name}.stl"
        mesh.export(path, file_type="stl")
        paths.append(path)
    return paths


if __name__ == "__main__":
    from app.model.urdf import write_urdf

    for p in write_meshes():
        m = trimesh.load(p, force="mesh")
        print(f"{p.name:16s} {len(m.faces):5d} faces  watertight={m.is_watertight}")
    print(write_urdf())
