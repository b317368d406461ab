"""``fibrewrap from-mujoco``: body poses over a sweep of one joint of a MuJoCo model.

At each value of the swept joint the model's equality constraints (the coupled joints of
a knee, connect and weld constraints) are solved for the other joints, with the swept
joint held: Gauss-Newton steps on MuJoCo's own constraint residuals and Jacobians
(``efc_pos``, ``efc_J`` of the equality rows), the smallest change of the free joints
that satisfies them, from the model's reference pose ``qpos0``.  The poses are then
MuJoCo's forward kinematics (``xpos``, ``xmat``).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .._validation.interop import check_body_names, check_sweep
from ..errors import InputError

MYO_SIM_PREFIX = "myo-sim:"
UNIT_SCALE = {"m": 1.0, "mm": 1000.0}


@dataclass(frozen=True)
class Sweep:
    """The poses of a joint sweep.

    Attributes
    ----------
    values : (steps,) float
        The swept joint at each step (rad for a hinge, model unit for a slide).
    poses : (steps, bodies, 4, 4) float
        Each body in the frame of ``frame`` (or the world), translations in ``units``.
    residual : float
        The largest equality-constraint residual left at any step.
    """

    values: np.ndarray
    poses: np.ndarray
    residual: float


def load_model(ref: str):
    """A compiled MjModel from an MJCF file, or ``myo-sim:NAME`` (myo-sim's composed models)."""
    import mujoco  # noqa: PLC0415

    if ref.startswith(MYO_SIM_PREFIX):
        name = ref[len(MYO_SIM_PREFIX) :]
        try:
            import warnings  # noqa: PLC0415

            from myo_sim.build.compose import build_spec  # noqa: PLC0415

            # myo-sim attaches specs without a prefix, and MuJoCo warns about it on stdout
            previous = mujoco.get_mju_user_warning()
            mujoco.set_mju_user_warning(lambda text: None)
            try:
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore")
                    return build_spec(name).compile()
            finally:
                mujoco.set_mju_user_warning(previous)
        except ImportError:
            raise InputError(f"{ref}: expected the myo-sim package to be installed") from None
        except ValueError as exc:
            raise InputError(f"{ref}: expected a myo-sim model name ({exc})") from None
    path = Path(ref)
    if not path.is_file():
        raise InputError(f"{ref}: expected an existing MuJoCo model file (MJCF)")
    try:
        return mujoco.MjModel.from_xml_path(str(path))
    except ValueError as exc:
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else "cannot be compiled"
        raise InputError(f"{ref}: expected a MuJoCo model (MJCF), got: {first}") from None


def _project(mujoco, model, data, dof: int, tol: float, max_iter: int = 100) -> float:
    """Solve the equality constraints in ``data.qpos`` with dof ``dof`` held; the residual."""
    for _ in range(max_iter):
        mujoco.mj_fwdPosition(model, data)
        rows = np.flatnonzero(
            data.efc_type[: data.nefc] == int(mujoco.mjtConstraint.mjCNSTR_EQUALITY)
        )
        if len(rows) == 0:
            return 0.0
        r = data.efc_pos[rows].copy()
        if np.max(np.abs(r)) <= tol:
            return float(np.max(np.abs(r)))
        jac = data.efc_J.reshape(-1, model.nv)[rows].copy()
        jac[:, dof] = 0.0
        dq = -np.linalg.lstsq(jac, r, rcond=None)[0]
        mujoco.mj_integratePos(model, data.qpos, dq, 1.0)
    mujoco.mj_fwdPosition(model, data)
    rows = np.flatnonzero(data.efc_type[: data.nefc] == int(mujoco.mjtConstraint.mjCNSTR_EQUALITY))
    return float(np.max(np.abs(data.efc_pos[rows]))) if len(rows) else 0.0


def sweep_joint(model, joint: str, values, bodies: list[str], frame: str | None = None,
                units: str = "m", path: str = "model", tol: float = 1e-12) -> Sweep:  # fmt: skip
    """Poses of ``bodies`` over values of ``joint``, the equality constraints solved.

    Parameters
    ----------
    model : mujoco.MjModel
    joint : str
        A hinge or slide joint.
    values : (steps,) float
        The joint's values (rad for a hinge).
    bodies : list of str
        MuJoCo body names.
    frame : str or None
        A body whose frame the poses are expressed in (it stays at the identity); None:
        the world.
    units : str
        ``"m"`` (MuJoCo's unit) or ``"mm"`` for the translations.
    path : str
        The model, named in messages.
    tol : float
        Largest equality residual accepted (model units: m, rad).

    Returns
    -------
    Sweep

    Raises
    ------
    InputError
        An unknown joint or body, or constraints that cannot be satisfied (naming the step).
    """
    import mujoco  # noqa: PLC0415

    values = np.asarray(values, float)
    lo, hi = (float(values.min()), float(values.max())) if len(values) else (0.0, 0.0)
    jid = check_sweep(model, joint, lo, hi, len(values), path)
    ids = check_body_names(model, bodies, path)
    fid = None if frame is None else check_body_names(model, [frame], path)[0]
    model.opt.jacobian = mujoco.mjtJacobian.mjJAC_DENSE
    model.opt.disableflags |= mujoco.mjtDisableBit.mjDSBL_CONTACT
    data = mujoco.MjData(model)
    data.qpos[:] = model.qpos0
    adr, dof = model.jnt_qposadr[jid], model.jnt_dofadr[jid]
    poses = np.empty((len(values), len(ids), 4, 4))
    worst = 0.0
    for s, v in enumerate(values):
        data.qpos[adr] = v
        res = _project(mujoco, model, data, dof, tol)
        if not res <= 10 * tol:
            raise InputError(f"{path}: --range: the equality constraints cannot be satisfied "
                             f"at {joint} = {v:g} (step {s}, residual {res:.3g})")  # fmt: skip
        worst = max(worst, res)
        mujoco.mj_kinematics(model, data)
        ref = np.eye(4) if fid is None else _pose(data, fid)
        inv = np.linalg.inv(ref)
        for k, b in enumerate(ids):
            poses[s, k] = inv @ _pose(data, b)
    poses[:, :, :3, 3] *= UNIT_SCALE[units]
    return Sweep(values=values, poses=poses, residual=worst)


def _pose(data, body: int) -> np.ndarray:
    out = np.eye(4)
    out[:3, :3] = data.xmat[body].reshape(3, 3)
    out[:3, 3] = data.xpos[body]
    return out


def write_motion_csv(path: Path, names: list[str], poses: np.ndarray, comment: str) -> None:
    """A fibrewrap motion file: ``step, body`` and the 16 numbers of each pose."""
    rows = [f"# {line}" for line in comment.splitlines()]
    rows.append("step,body," + ",".join(f"m{i}{j}" for i in range(4) for j in range(4)))
    for s in range(poses.shape[0]):
        for b, name in enumerate(names):
            rows.append(f"{s},{name}," + ",".join(repr(float(x)) for x in poses[s, b].ravel()))
    Path(path).write_text("\n".join(rows) + "\n")
