"""`mimicbench robots list` and `mimicbench robots check NAME`."""

from __future__ import annotations

from bench.commands import emit
from bench.robots import load_robot, robot_names


def robots_list(as_json: bool) -> None:
    rows = []
    for name in robot_names():
        robot = load_robot(name)
        rows.append(
            {
                "name": name,
                "description": robot.spec.description,
                "urdf": robot.urdf_path.name,
                "mass_kg": robot.mass_kg,
                "joints": len(robot.joint_names),
                "upper_body_joints": list(robot.upper_joint_names),
                "locked_joints": list(robot.locked_joint_names),
            }
        )
    emit({"robots": rows}, as_json, _list_text)


def _list_text(obj: dict) -> str:
    lines = [
        f"{r['name']:<8} {r['joints']:>3} joints ({len(r['upper_body_joints'])} upper body), "
        f"{r['mass_kg']:.1f} kg  {r['description']}"
        for r in obj["robots"]
    ]
    return "\n".join(lines) if lines else "no robots"


def robots_check(name: str, as_json: bool) -> None:
    robot = load_robot(name)
    from bench.robots.agreement import check

    emit(check(robot), as_json, _check_text)


def _check_text(obj: dict) -> str:
    p, m = obj["pinocchio"], obj["mujoco"]
    return "\n".join(
        [
            f"robot: {obj['robot']}",
            f"pinocchio: nq={p['nq']} nv={p['nv']} mass={p['mass_kg']:.6f} kg",
            f"mujoco:    nq={m['nq']} nv={m['nv']} mass={m['mass_kg']:.6f} kg",
            f"max body mass diff:   {obj['max_body_mass_diff_kg']:.3g} kg",
            f"max inertia diff:     {obj['max_inertia_diff']:.3g} kg.m^2",
            f"inverse dynamics max diff: {obj['inverse_dynamics_max_diff_nm']:.3g} N.m",
            f"upper-body joints ({len(obj['upper_body_joints'])}): {', '.join(obj['upper_body_joints'])}",
            f"stands 10 s: {obj['stands_10s']}",
            f"standing ZMP margin: {obj['standing_zmp_margin_m']:.4f} m",
        ]
    )
