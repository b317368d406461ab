"""Write flexion.csv and scene.toml: the knee demo (right knee of myo-sim's leg, 0 to 90 degrees).

Motion: ``fibrewrap from-mujoco`` on myo-sim's own MuJoCo leg model (``myo-sim:myolegs``),
``knee_angle_r`` from 0 to 90 degrees in 61 steps, the model's coupled knee joints
(translations, rotations, patella) solved at each step; poses in the femur frame (the
femur stays still), in mm.

Attachments: each fibre's end is the closest point of the mesh surface to a target
placed from a published landmark description (the sources are in the scene's header and
in docs/knee.md).  Frames (myo-sim, right leg): +x anterior, +y superior, +z lateral;
femur points in the femur frame, tibia points in the tibia frame, mm.

Run ``python make_knee.py`` in this folder to regenerate both files.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

HERE = Path(__file__).parent
STEPS, FLEXION = 61, 90.0
BODIES = {"femur": "femur_r", "tibia": "tibia_r", "fibula": "tibia_r", "patella": "patella_r"}
MESHES = {"femur": "r_femur.stl", "tibia": "r_tibia.stl", "fibula": "r_fibula.stl",
          "patella": "r_patella.stl"}  # fmt: skip
SMCL_FEMUR_OFFSET = np.array([-4.8, 3.2, 0.0])  # LaPrade 2007: posterior 4.8, proximal 3.2 mm
SMCL_TIBIA_DISTAL = 61.2  # LaPrade 2007: mm distal to the joint line


def flexion(out: Path) -> np.ndarray:
    """Write the motion (61 steps); return the poses (steps, bodies, 4, 4), mm."""
    from fibrewrap.interop.mujoco import load_model, sweep_joint, write_motion_csv

    model = load_model("myo-sim:myolegs")
    angles = np.linspace(0.0, FLEXION, STEPS)
    sweep = sweep_joint(model, "knee_angle_r", np.radians(angles), list(BODIES.values()),
                        frame="femur_r", units="mm", path="myo-sim:myolegs")  # fmt: skip
    comment = (
        f"knee demo: knee_angle_r from 0 to {FLEXION:g} deg in {STEPS} steps on myo-sim's "
        "MuJoCo leg (myo-sim:myolegs),\nthe coupled knee joints solved (largest residual "
        f"{sweep.residual:.1g}); poses in the femur frame, mm; written by make_knee.py"
    )
    write_motion_csv(out, list(BODIES), sweep.poses, comment)
    return sweep.poses


def meshes() -> dict:
    """The bone meshes in their own frames, mm (repaired as the scene loads them)."""
    import myo_sim

    from fibrewrap.mesh import load_mesh

    folder = Path(myo_sim.__file__).parent / "models" / "meshes"
    return {n: load_mesh(folder / f, mesh_units="m", units="mm")[0] for n, f in MESHES.items()}


def on_surface(mesh, targets) -> np.ndarray:
    """The closest surface points of ``mesh`` to ``targets`` (k, 3)."""
    from fibrewrap.mesh.proximity import closest_point

    return closest_point(mesh, np.asarray(targets, float))[0]


def landmarks(m: dict) -> dict:
    """Bony landmarks measured on the meshes: epicondyle, joint line, tibial levels (mm)."""
    fv, tv = np.asarray(m["femur"].vertices), np.asarray(m["tibia"].vertices)
    distal = (fv[:, 1] > -415) & (fv[:, 1] < -385)
    epicondyle = fv[distal][np.argmin(fv[distal, 2])]  # most medial point of the medial condyle
    medial = (tv[:, 2] < -8) & (tv[:, 2] > -28) & (np.abs(tv[:, 0]) < 15)
    joint_line = float(tv[medial, 1].max())  # top of the medial plateau, tibia frame
    level = joint_line - SMCL_TIBIA_DISTAL
    band = np.abs(tv[:, 1] - level) < 6.0
    medial_border = tv[band][np.argmin(tv[band, 2])]
    return {"epicondyle": epicondyle, "joint_line": joint_line, "smcl_level": level,
            "medial_border": medial_border}  # fmt: skip


def _segment_distance(p1, q1, p2, q2, samples: int = 200) -> float:
    """Smallest distance between segments p1-q1 and p2-q2 (sampled), mm."""
    t = np.linspace(0.0, 1.0, samples)[:, None]
    a, b = p1 + t * (q1 - p1), p2 + t * (q2 - p2)
    return float(np.min(np.linalg.norm(a[:, None] - b[None], axis=2)))


def side_by_side(femoral, tibial, pose_femur, pose_tibia) -> list[int]:
    """The pairing of tibial with femoral footprints whose fibres run furthest apart at 0 deg.

    Fibres of one ligament that cross each other at the first step are pushed apart by the
    cold start in a direction of its choosing; paired so that they run side by side, they
    start as a band.
    """
    import itertools

    fw = [pose_femur[:3, :3] @ p + pose_femur[:3, 3] for p in femoral]
    tw = [pose_tibia[:3, :3] @ p + pose_tibia[:3, 3] for p in tibial]
    best, order = -1.0, None
    for perm in itertools.permutations(range(len(tibial))):
        d = min(_segment_distance(fw[i], tw[perm[i]], fw[j], tw[perm[j]])
                for i in range(len(fw)) for j in range(i + 1, len(fw)))  # fmt: skip
        if d > best:
            best, order = d, list(perm)
    return order


def fibre_ends(m: dict, lm: dict, poses) -> list[tuple[str, np.ndarray, np.ndarray]]:
    """(name, femur point, tibia point) of every fibre, from the landmark targets."""
    jl = lm["joint_line"]
    out = []
    # ACL: femur, posterior part of the medial wall of the lateral condyle (in the notch);
    # tibia, anterior intercondylar area, in front of the medial tibial spine
    # (the targets nearest the first choices whose ends clear the other bone, see
    # END_MARGIN: the first ones came within 0.5 mm of it in flexion)
    acl_f = [(-6.0, -417.0, 3.0), (-12.0, -412.0, 3.0), (-11.0, -423.0, 3.0)]
    acl_t = [(5.0, jl + 3, -2.5), (10.0, jl + 3, -1.0), (13.5, jl + 3, -3.0)]
    # PCL: femur, anterior part of the lateral wall of the medial condyle (notch roof);
    # tibia, posterior intercondylar area, running onto the posterior tibia below the plateau
    pcl_f = [(3.0, -417.0, -1.0), (0.0, -414.5, -2.5), (-2.0, -421.0, -1.0)]
    pcl_t = [(-40.0, jl - 10, 3.0), (-40.0, jl - 15, 8.0), (-40.0, jl - 13, -2.0)]
    for name, fs, ts in (("ACL", acl_f, acl_t), ("PCL", pcl_f, pcl_t)):
        fp, tp = on_surface(m["femur"], fs), on_surface(m["tibia"], ts)
        if name == "ACL":  # the ACL's three fibres side by side at 0 degrees, not crossed
            tp = tp[side_by_side(fp, tp, poses[0, 0], poses[0, 1])]
        out += [(f"{name}{k + 1}", fp[k], tp[k]) for k in range(3)]
    # sMCL: femur 3.2 mm proximal and 4.8 mm posterior to the medial epicondyle;
    # tibia 61.2 mm distal to the joint line on the medial tibia (LaPrade 2007)
    ep = lm["epicondyle"] + SMCL_FEMUR_OFFSET
    mb = lm["medial_border"]
    smcl_f = [ep + (dx, 0.0, -5.0) for dx in (-3.0, 0.0, 3.0)]
    smcl_t = [(mb[0] + dx, lm["smcl_level"], mb[2] - 5.0) for dx in (-6.0, 0.0, 6.0)]
    fp, tp = on_surface(m["femur"], smcl_f), on_surface(m["tibia"], smcl_t)
    out += [(f"sMCL{k + 1}", fp[k], tp[k]) for k in range(3)]
    return out


# per fibre: spheres, radius (mm), Blankevoort stiffness (N per unit strain, Lenhart 2015)
FIBRE_KIND = {
    "ACL": (30, 1.5, (820.0, 820.0, 820.0)),
    "PCL": (30, 1.75, (900.0, 900.0, 300.0)),  # two anterolateral, one posteromedial
    "sMCL": (40, 1.0, (500.0, 500.0, 500.0)),
}
# via hints (femur frame, mm) for the cold start: points in the notch, between the walls,
# where the ACL fibres' start clears the bones' spheres (their straight lines graze the
# notch walls' spheres by up to 0.4 mm, and the shortest detour the cold start then finds
# for them runs through the lateral condyle, inside which the trees have no spheres)
VIA = {"ACL1": (7.4, -423.4, -4.0), "ACL2": (-5.6, -414.5, -0.9), "ACL3": (-4.1, -419.6, -1.4)}
SLACK_BELOW_SHORTEST = 0.03  # rest length: 3 % below the fibre's shortest straight line
# every end stays this far (mm) beyond its fibre's radius from each bone it is not attached
# to, at every step: the trees' leaves stand up to 2.3 mm out of the meshes, and an end
# sphere that meets another bone's leaf is refused before the step is solved
END_MARGIN = 2.5


def straight_lengths(poses, fp, tp) -> np.ndarray:
    """(steps,) distance between a femur point and a tibia point over the motion."""
    a = poses[:, 0, :3, :3] @ fp + poses[:, 0, :3, 3]
    b = poses[:, 1, :3, :3] @ tp + poses[:, 1, :3, 3]
    return np.linalg.norm(b - a, axis=1)


def end_clearances(m: dict, poses, ends) -> list[tuple[str, str, float]]:
    """(fibre, bone, mm) for every end and every bone it is not attached to: the smallest
    distance over the motion between the end's sphere (the fibre's radius) and the mesh."""
    from fibrewrap.mesh.proximity import closest_point

    names, out = list(MESHES), []
    for name, fp, tp in ends:
        radius = FIBRE_KIND[name.rstrip("0123456789")][1]
        for body, point in ((0, fp), (1, tp)):
            world = poses[:, body, :3, :3] @ point + poses[:, body, :3, 3]  # (steps, 3)
            for other, bone in enumerate(names):
                if other == body or BODIES[bone] == BODIES[names[body]]:
                    continue  # (the fibula rides in the tibia's frame)
                inv = np.linalg.inv(poses[:, other])
                local = np.einsum("sij,sj->si", inv[:, :3, :3], world) + inv[:, :3, 3]
                gap = np.linalg.norm(closest_point(m[bone], local)[0] - local, axis=1)
                out.append((name, bone, float(gap.min()) - radius))
    return out


def _vec(p) -> str:
    return "[" + ", ".join(f"{float(v):.3f}" for v in p) + "]"


def fibre_tables(poses, ends) -> list[str]:
    """The [[fibre]] tables, with each fibre's straight-length range as a comment."""
    lines = []
    for name, fp, tp in ends:
        kind = name.rstrip("0123456789")
        spheres, radius, stiffness = FIBRE_KIND[kind]
        k = stiffness[int(name[len(kind) :]) - 1]
        lengths = straight_lengths(poses, fp, tp)
        rest = round(float(lengths.min()) * (1.0 - SLACK_BELOW_SHORTEST), 3)
        lines += [
            "",
            f"# {name}: straight line {lengths[0]:.1f} mm at 0 deg, {lengths.min():.1f} to "
            f"{lengths.max():.1f} mm over the flexion",
            "[[fibre]]",
            f'name = "{name}"',
            f'origin = {{ body = "femur", point = {_vec(fp)} }}',
            f'insertion = {{ body = "tibia", point = {_vec(tp)} }}',
            f"spheres = {spheres}",
            f"radius = {radius}",
            f'material = {{ law = "blankevoort", stiffness = {k}, transition_strain = 0.06 }}',
            f"rest_length = {rest}",
        ]
        if name in VIA:
            lines.append(f'via = [{{ body = "femur", point = {_vec(VIA[name])} }}]')
    return lines


def body_tables() -> list[str]:
    tree = 'tree = { method = "burst", levels = 5, branching = 8, samples = 2000 }'
    lines = []
    for name, mesh in MESHES.items():
        lines += ["", "[[body]]", f'name = "{name}"', f'mesh = "myo-sim:{mesh}"']
        lines += ['mesh_units = "m"', tree]
    return lines


HEADER = """\
# fibrewrap demo knee: the cruciates and the superficial MCL of the right knee, flexed
# from 0 to 90 degrees. Written by make_knee.py (python make_knee.py regenerates it).
#
# Bones: myo-sim 0.2.4 (Apache-2.0), right leg (r_femur, r_tibia, r_fibula, r_patella
# meshes, in metres), in their body frames of myo-sim's MuJoCo leg model (femur_r,
# tibia_r, patella_r; the fibula shares the tibia frame). The world frame is the femur
# frame: +x anterior, +y superior, +z lateral (side = "right": the pictures' medial
# view looks from -z). The femur stays still.
#
# Motion (flexion.csv): fibrewrap from-mujoco on myo-sim's own MuJoCo leg model
# (myo-sim:myolegs), knee_angle_r from 0 to 90 degrees in 61 steps; at each step the
# model's equality constraints (the tibia's two translations and two rotations and the
# patella's three joints, all coupled to the knee angle) are solved; poses in mm.
#
# Attachments (each the closest mesh point to a target placed by these descriptions):
# - ACL (3 fibres): femur, posterior part of the medial surface of the lateral femoral
#   condyle (in the notch); tibia, the anterior intercondylar area in front of the medial
#   tibial spine. Girgis FG, Marshall JL, Monajem A (1975) The cruciate ligaments of the
#   knee joint. Clin Orthop Relat Res 106:216-231.
# - PCL (3 fibres): femur, the lateral surface of the medial femoral condyle in the
#   anterior part of the notch; tibia, the posterior intercondylar area, reaching onto
#   the posterior surface of the tibia below the plateau. Girgis et al. 1975.
# - Superficial MCL (3 fibres): femur 3.2 mm proximal and 4.8 mm posterior to the medial
#   epicondyle (the most medial point of the medial condyle on this mesh); tibia 61.2 mm
#   distal to the joint line (the top of the medial plateau), on the medial tibia; the
#   fibres wrap the medial tibial condyle. LaPrade RF, Engebretsen AH, Ly TV, et al.
#   (2007) The anatomy of the medial part of the knee. J Bone Joint Surg Am
#   89(9):2000-2010.
# The footprints of one ligament are spread a few mm (the three fibres' end spheres do
# not overlap), and the cruciate footprints chosen within these regions so that the ACL
# and the PCL cross in both the sagittal and the frontal view, as they do. The ACL's
# tibial footprints are paired with its femoral ones so that its fibres run side by side
# at 0 degrees, and each ACL fibre has a via hint in the notch between the condyles: its
# straight line grazes the spheres of the notch walls, and without the hint the cold
# start's shortest way around runs inside the lateral condyle (a sphere tree has spheres
# along the surface, none deep inside).
#
# Material: Blankevoort, tension only, per fibre, PUBLISHED stiffness: Lenhart RL,
# Kaiser J, Smith CR, Thelen DG (2015) Ann Biomed Eng 43(11):2675-2685 (OpenSim-JAM):
# ACL 820 N, PCL anterolateral 900 N and posteromedial 300 N, MCL 500 N per unit strain;
# transition strain 0.06 (OpenSim's default). Lenhart's model has 5 to 6 fibres a bundle
# where this scene has 3 a ligament, so the ligaments here are less stiff overall.
# ILLUSTRATIVE (no source claimed): the rest lengths, 3 % below each fibre's shortest
# straight line over the flexion so that every fibre is taut at every step (a slack
# tension-only chain has no unique equilibrium); the sphere counts and radii (30 spheres
# of 1.5 mm for the ACL and 1.75 mm for the PCL, three side by side about a cruciate's
# width of about a centimetre; sMCL 40 of 1.0 mm). In this model's kinematics the ACL's
# straight line shortens and the PCL's lengthens strongly with flexion (the model's
# flexion axis lies in front of the posterior condyles' centres), so with these rest
# lengths the ACL is far more strained in extension than a real ACL: read its forces as
# illustrative.
#
# Trees: Burst, 5 levels of 8 children from 2000 surface samples (leaves stand about
# 0.8 mm out of the meshes, up to 2.3 mm); nodes within 3.5 mm of their attachment do
# not collide with their own bone (solver.attachment_clearance).
"""


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default=str(HERE), help="folder for scene.toml, flexion.csv")
    args = parser.parse_args()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    poses = flexion(out / "flexion.csv")
    m = meshes()
    ends = fibre_ends(m, landmarks(m), poses)
    near = [f"{f} {d:.2f} mm from the {b}" for f, b, d in end_clearances(m, poses, ends)
            if d < END_MARGIN]  # fmt: skip
    if near:
        raise SystemExit(f"make_knee.py: ends closer than {END_MARGIN} mm: " + "; ".join(near))
    angles = np.linspace(0.0, FLEXION, STEPS)
    lines = [
        HEADER.rstrip(),
        "",
        'units = "mm"',
        'side = "right"',
        *body_tables(),
        *fibre_tables(poses, ends),
    ]
    values = ", ".join(f"{a:g}" for a in angles)
    lines += ["", "[motion]", 'file = "flexion.csv"',
              f'coordinate = {{ name = "knee flexion", unit = "deg", values = [{values}] }}',
              "", "[solver]", "tolerance = 1e-8", "max_iterations = 200",
              "attachment_clearance = 3.5"]  # fmt: skip
    (out / "scene.toml").write_text("\n".join(lines).lstrip() + "\n")


if __name__ == "__main__":
    main()
