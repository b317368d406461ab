"""Write a small OpenSim model with ligaments, its meshes and a motion (docs/opensim.md).

Two bodies, ``thigh`` (welded to ground) and ``shank`` (a pin joint ``knee``, its
coordinate ``knee_flexion``), each with a cylinder mesh on an offset frame; two
Blankevoort1991Ligaments, one of them over a WrapCylinder; a plugin force of the JAM
models (``Smith2018ArticularContactForce``, which stock OpenSim cannot load) added to the
file, which fibrewrap names and leaves out; a .mot of 5 rows in degrees.
Needs the ``opensim`` package (``pip install 'fibrewrap[opensim]'``).

    python make_model.py OUT_DIR
"""

from __future__ import annotations

import sys
from pathlib import Path

import opensim as osim
import trimesh


def main(out: Path) -> None:
    (out / "Geometry").mkdir(parents=True, exist_ok=True)
    # bones as closed 16-sided cylinders along z (rotated to -y by their mesh frames)
    for name, radius, z in (("thigh", 0.03, -0.2), ("shank", 0.025, -0.2)):
        bone = trimesh.creation.cylinder(radius=radius, height=0.32, sections=16)
        bone.apply_translation((0, 0, z)).export(out / "Geometry" / f"{name}.stl")
    m = osim.Model()
    m.setName("two_segment_knee")
    thigh = osim.Body("thigh", 5.0, osim.Vec3(0), osim.Inertia(0.1))
    shank = osim.Body("shank", 3.0, osim.Vec3(0), osim.Inertia(0.05))
    m.addBody(thigh)
    m.addBody(shank)
    upright = osim.Rotation(-1.5707963267948966, osim.Vec3(1, 0, 0))  # capsules along -y
    for body, name in ((thigh, "thigh"), (shank, "shank")):
        frame = osim.PhysicalOffsetFrame(f"{name}_mesh_frame", body, osim.Transform(upright))
        body.addComponent(frame)
        frame.attachGeometry(osim.Mesh(f"{name}.stl"))
    z = osim.Vec3(0)
    m.addJoint(osim.WeldJoint("hip", m.getGround(), osim.Vec3(0, 1, 0), z, thigh, z, z))
    knee = osim.PinJoint("knee", thigh, osim.Vec3(0, -0.4, 0), z, shank, z, z)
    knee.updCoordinate().setName("knee_flexion")
    m.addJoint(knee)
    wrap = osim.WrapCylinder()
    wrap.setName("knee_wrap")
    wrap.set_radius(0.035)
    wrap.set_length(0.1)
    wrap.set_translation(osim.Vec3(0, -0.4, 0))
    thigh.addWrapObject(wrap)
    for name, a, b, k, slack in (
        ("lig_anterior", (0.032, -0.38, 0.0), (0.027, -0.05, 0.0), 800.0, 0.066),
        ("lig_posterior", (-0.032, -0.37, 0.01), (-0.027, -0.04, 0.01), 500.0, 0.062),
    ):
        lig = osim.Blankevoort1991Ligament(name, thigh, osim.Vec3(*a), shank, osim.Vec3(*b))
        lig.set_linear_stiffness(k)
        lig.set_slack_length(slack)
        if name == "lig_anterior":
            lig.updGeometryPath().addPathWrap(wrap)
        m.addForce(lig)
    m.finalizeConnections()
    m.printToXML(str(out / "knee.osim"))
    text = (out / "knee.osim").read_text()
    plugin = '<Smith2018ArticularContactForce name="tf_contact" />'
    text = text.replace('<ForceSet name="forceset">\n\t\t\t<objects>',
                        '<ForceSet name="forceset">\n\t\t\t<objects>' + plugin, 1)  # fmt: skip
    (out / "knee.osim").write_text(text)
    rows = "".join(f"{0.25 * i:g}\t{a:g}\n" for i, a in enumerate((0, 15, 30, 45, 60)))
    (out / "flexion.mot").write_text(
        "flexion\nversion=1\nnRows=5\nnColumns=2\ninDegrees=yes\nendheader\n"
        f"time\tknee_flexion\n{rows}"
    )
    print(f"wrote {out / 'knee.osim'}, {out / 'flexion.mot'} and the meshes in {out / 'Geometry'}")


if __name__ == "__main__":
    main(Path(sys.argv[1] if len(sys.argv) > 1 else "opensim_model"))
