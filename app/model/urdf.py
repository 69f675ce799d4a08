"""Write the Diablo URDF from :mod:`app.model.dimensions`.

The URDF carries what URDF can say: links, masses, inertias, joints and limits, primitive
collision shapes and the project's visual meshes. What it cannot say (actuators, the pitch
lock, contact settings, sensors) is added in :mod:`app.model.scene` through ``mujoco.MjSpec``.

Run ``python -m app.model.urdf`` to regenerate ``assets/diablo/diablo.urdf``.
"""

from __future__ import annotations

from pathlib import Path
from xml.sax.saxutils import quoteattr

from app.model import dimensions as D

ASSETS = Path(__file__).resolve().parents[2] / "assets" / "diablo"
URDF_PATH = ASSETS / "diablo.urdf"

# Visual placement of the leg plates. The leg meshes are symmetric in y; their lateral
# offsets live in the visual origins. The thigh plate sits just outboard of the hip housing
# and the shank plate just inboard of the tyre, so neither cuts through the housing or the
# tyre at any leg length in LEG_RANGE. Visual only: inertias and joints are unaffected.
LEG_PLATE_THICKNESS = 0.015
_VISUAL_GAP = 0.001
THIGH_VISUAL_Y = D.HIP_HOUSING_LENGTH / 2 + _VISUAL_GAP + LEG_PLATE_THICKNESS / 2  # from hip
SHANK_VISUAL_Y = (  # from the knee, negative: inboard
    D.TRACK_WIDTH / 2 - D.WHEEL_WIDTH / 2 - _VISUAL_GAP - LEG_PLATE_THICKNESS / 2
    - (D.HIP_HOUSING_Y + D.THIGH_Y)
)

COLORS = {
    "body": "0.82 0.84 0.86 1",
    "dark": "0.16 0.17 0.19 1",
    "accent": "0.95 0.55 0.10 1",
    "tyre": "0.08 0.08 0.08 1",
    "hub": "0.55 0.57 0.60 1",
}


def _f(*values: float) -> str:
    return " ".join(f"{v:.6g}" for v in values)


def _inertial(mass: float, ixx: float, iyy: float, izz: float, xyz=(0.0, 0.0, 0.0)) -> str:
    return (
        f'    <inertial><origin xyz="{_f(*xyz)}" rpy="0 0 0"/><mass value="{mass:.6g}"/>'
        f'<inertia ixx="{ixx:.6g}" ixy="0" ixz="0" iyy="{iyy:.6g}" iyz="0" izz="{izz:.6g}"/>'
        "</inertial>\n"
    )


def _visual(link: str, mesh: str, color: str, xyz=(0.0, 0.0, 0.0),
            rpy=(0.0, 0.0, 0.0)) -> str:
    # A unique visual name that differs from every link name: yourdfpy names the scene graph
    # node of a visual after it, and MuJoCo names the visual's mesh geom after it.
    name = f"{link}_{Path(mesh).stem}_visual"
    return (
        f'    <visual name="{name}"><origin xyz="{_f(*xyz)}" rpy="{_f(*rpy)}"/>'
        f"<geometry><mesh filename={quoteattr('meshes/' + mesh)}/></geometry>"
        f'<material name="{color}"/></visual>\n'
    )


def _box_collision(size, xyz=(0.0, 0.0, 0.0)) -> str:
    return (
        f'    <collision><origin xyz="{_f(*xyz)}" rpy="0 0 0"/>'
        f'<geometry><box size="{_f(*size)}"/></geometry></collision>\n'
    )


def _cylinder_inertia(mass: float, radius: float, length: float) -> tuple[float, float, float]:
    """Inertia of a cylinder whose axis is y."""
    side = mass * (3 * radius**2 + length**2) / 12
    return side, mass * radius**2 / 2, side


def _link_inertia(mass: float) -> tuple[float, float, float]:
    """Inertia of a thin leg link of length LINK along z, about its centre."""
    return mass * D.LINK**2 / 12, mass * D.LINK**2 / 12, mass * 1e-4


def _body_links() -> list[str]:
    """The base link (torso) and the two cross bars fixed to it."""
    parts = []
    parts.append('  <link name="base_link">\n')
    parts.append(_inertial(D.BASE_MASS, *D.BASE_INERTIA, xyz=(0.0, 0.0, D.BASE_BOX_CENTER_Z)))
    parts.append(_visual("base_link", "body.stl", "body"))
    parts.append(_visual("base_link", "body_trim.stl", "dark"))
    parts.append(_visual("base_link", "body_eyes.stl", "accent"))
    parts.append(_box_collision(D.BASE_BOX, xyz=(0.0, 0.0, D.BASE_BOX_CENTER_Z)))
    parts.append("  </link>\n")

    bar_z = D.BAR_TOP_Z - D.BAR_SIZE[2] / 2
    for tag, x in (("front", D.BAR_X), ("rear", -D.BAR_X)):
        bx, by, bz = D.BAR_SIZE
        parts.append(f'  <link name="bar_{tag}">\n')
        parts.append(
            _inertial(
                D.BAR_MASS,
                D.BAR_MASS * (by**2 + bz**2) / 12,
                D.BAR_MASS * (bx**2 + bz**2) / 12,
                D.BAR_MASS * (bx**2 + by**2) / 12,
            )
        )
        parts.append(_visual(f"bar_{tag}", "bar.stl", "dark"))
        parts.append(_box_collision(D.BAR_SIZE))
        parts.append("  </link>\n")
        parts.append(
            f'  <joint name="bar_{tag}_fixed" type="fixed"><parent link="base_link"/>'
            f'<child link="bar_{tag}"/><origin xyz="{_f(x, 0, bar_z)}" rpy="0 0 0"/></joint>\n'
        )
    return parts


def _leg_links(side: str, sign: float) -> list[str]:
    """One side's hip housing, thigh, shank and wheel, and the joints between them."""
    parts = []
    hx, hy, hz = _cylinder_inertia(D.HIP_HOUSING_MASS, D.HIP_HOUSING_RADIUS,
                                   D.HIP_HOUSING_LENGTH)
    parts.append(f'  <link name="hip_housing_{side}">\n')
    parts.append(_inertial(D.HIP_HOUSING_MASS, hx, hy, hz))
    parts.append(_visual(f"hip_housing_{side}", "hip_housing.stl", "dark"))
    parts.append("  </link>\n")
    parts.append(
        f'  <joint name="hip_housing_{side}_fixed" type="fixed"><parent link="base_link"/>'
        f'<child link="hip_housing_{side}"/>'
        f'<origin xyz="{_f(0, sign * D.HIP_HOUSING_Y, 0)}" rpy="0 0 0"/></joint>\n'
    )
    # Thigh: from the hip (at the housing) down to the knee.
    parts.append(f'  <link name="thigh_{side}">\n')
    parts.append(_inertial(D.THIGH_MASS, *_link_inertia(D.THIGH_MASS),
                           xyz=(0, sign * D.THIGH_Y / 2, -D.LINK / 2)))
    parts.append(_visual(f"thigh_{side}", "thigh.stl", "accent",
                         xyz=(0, sign * THIGH_VISUAL_Y, 0)))
    parts.append("  </link>\n")
    lo, hi = D.HIP_LIMITS
    parts.append(
        f'  <joint name="hip_{side}" type="revolute"><parent link="hip_housing_{side}"/>'
        f'<child link="thigh_{side}"/><origin xyz="0 0 0" rpy="0 0 0"/>'
        f'<axis xyz="0 1 0"/><limit lower="{lo:.6g}" upper="{hi:.6g}" effort="60" '
        f'velocity="20"/></joint>\n'
    )
    parts.append(f'  <link name="shank_{side}">\n')
    parts.append(_inertial(D.SHANK_MASS, *_link_inertia(D.SHANK_MASS),
                           xyz=(0, sign * D.SHANK_Y / 2, -D.LINK / 2)))
    parts.append(_visual(f"shank_{side}", "shank.stl", "dark",
                         xyz=(0, sign * SHANK_VISUAL_Y, 0)))
    parts.append("  </link>\n")
    lo, hi = D.KNEE_LIMITS
    parts.append(
        f'  <joint name="knee_{side}" type="revolute"><parent link="thigh_{side}"/>'
        f'<child link="shank_{side}"/>'
        f'<origin xyz="{_f(0, sign * D.THIGH_Y, -D.LINK)}" rpy="0 0 0"/>'
        f'<axis xyz="0 1 0"/><limit lower="{lo:.6g}" upper="{hi:.6g}" effort="60" '
        f'velocity="20"/></joint>\n'
    )
    parts.append(f'  <link name="wheel_{side}">\n')
    parts.append(_inertial(D.WHEEL_MASS, *D.WHEEL_INERTIA))
    parts.append(_visual(f"wheel_{side}", "tyre.stl", "tyre"))
    parts.append(_visual(f"wheel_{side}", "hub.stl", "hub", xyz=(0, sign * 0.002, 0)))
    parts.append(
        '    <collision><origin xyz="0 0 0" rpy="1.5707963 0 0"/>'
        f'<geometry><cylinder radius="{D.WHEEL_RADIUS:.6g}" length="{D.WHEEL_WIDTH:.6g}"/>'
        "</geometry></collision>\n"
    )
    parts.append("  </link>\n")
    parts.append(
        f'  <joint name="wheel_{side}" type="continuous"><parent link="shank_{side}"/>'
        f'<child link="wheel_{side}"/>'
        f'<origin xyz="{_f(0, sign * D.SHANK_Y, -D.LINK)}" rpy="0 0 0"/>'
        '<axis xyz="0 1 0"/><limit effort="10" velocity="40"/></joint>\n'
    )
    return parts


def build_urdf() -> str:
    parts = ['<?xml version="1.0"?>\n<robot name="diablo">\n']
    for name, rgba in COLORS.items():
        parts.append(f'  <material name="{name}"><color rgba="{rgba}"/></material>\n')

    parts += _body_links()
    for side, sign in (("left", 1.0), ("right", -1.0)):
        parts += _leg_links(side, sign)
    parts.append("</robot>\n")
    return "".join(parts)


def write_urdf(path: Path = URDF_PATH) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(build_urdf())
    return path


if __name__ == "__main__":
    print(write_urdf())
