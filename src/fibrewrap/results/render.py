"""Rendered pictures of bones and fibres: PyVista (VTK) off screen, composed with matplotlib."""

from __future__ import annotations

import subprocess
import sys
from dataclasses import dataclass

import numpy as np

FIBRE_COLOURS = (
    "#1f77b4", "#ff7f0e", "#2ca02c", "#d62728", "#9467bd",
    "#8c564b", "#e377c2", "#17becf", "#bcbd22", "#7f7f7f",
)  # fmt: skip
"""One colour per fibre (matplotlib's tab10, grey last), repeated past ten fibres."""
BONE_COLOURS = ("#e8dcc0", "#d9cdb8", "#efe3c9", "#ddd2bd", "#e4d6b4")
"""Bone tints, one a body in turn, so that neighbouring bones can be told apart."""
BONE_AMBIENT = 0.15
BONE_SPECULAR = 0.15
PATCH_COLOUR = "#111111"
"""Where a fibre touches a bone: a dark disc on the bone's surface."""
PATCH_SCALE = 1.7
"""A contact patch's radius over the fibre's sphere radius (it shows round the tube)."""
PATCH_SIDES = 16
PATCH_LIFT = 0.02
"""How far a patch is lifted off the surface, over the sphere radius (no z-fighting)."""
TENSION_CMAP = "plasma"
"""The colour map of fibre tension (N)."""
TUBE_SIDES = 16
FRAME_MARGIN = 1.3
"""The view's half-height over the fibres' half-extent."""
BACKGROUND = "white"
PROBE_TIMEOUT_S = 60
ID_STEP = 23
"""Red levels between the flat colours of two bodies in an id picture."""
ID_TOLERANCE = 4
"""How far (in levels) an id picture's pixel may be from a body's colour (anti-aliasing)."""
LABEL_MIN_PX = 12
"""A body's name is written where at least this many pixels of it are seen around."""


@dataclass(frozen=True)
class View:
    """A camera direction: looking at the fibres from ``direction``, ``up`` upwards.

    Named for OpenSim's ground axes (+x anterior, +y superior, +z to the subject's
    right), as in myo-sim's models: see :func:`views_for`.
    """

    name: str
    direction: tuple
    up: tuple


def views_for(side: str) -> tuple[View, View, View]:
    """The medial, anterior and posterior views of a limb on ``side`` ("left" or "right").

    Medial is +z for a left limb and -z for a right one (the scene's ``side``).
    """
    medial = 1.0 if side == "left" else -1.0
    up = (0.0, 1.0, 0.0)
    return (
        View("medial", (0.0, 0.0, medial), up),
        View("anterior", (1.0, 0.0, 0.0), up),
        View("posterior", (-1.0, 0.0, 0.0), up),
    )


@dataclass(frozen=True)
class Frame:
    """What one step puts on screen, world frame, scene unit.

    Attributes
    ----------
    poses : (bodies, 4, 4) float
        Where every body's frame is at the step.
    nodes, radii, tensions : list per fibre
        (n_i, 3) nodes, (n_i,) sphere radii, (n_i - 1,) segment forces (N).
    patches : (k, 3) float, (k, 3) float, (k,) float
        Contact points on the bones' surfaces, their outward normals, their radii.
    """

    poses: np.ndarray
    nodes: list
    radii: list
    tensions: list
    patches: tuple


def _rgb(colour: str) -> tuple[float, float, float]:
    return tuple(int(colour[k : k + 2], 16) / 255.0 for k in (1, 3, 5))


def patch_mesh(points, normals, radii):
    """One PolyData of flat discs: a contact patch at each point, facing along its normal.

    Parameters
    ----------
    points, normals : (k, 3) float
    radii : (k,) float
        The touching spheres' radii; a disc's radius is :data:`PATCH_SCALE` times that.

    Returns
    -------
    pyvista.PolyData or None
        None for no patches.
    """
    points, normals = np.asarray(points, float), np.asarray(normals, float)
    if not len(points):
        return None
    pv = _pyvista()
    k, m = len(points), PATCH_SIDES
    # two unit vectors across each normal
    helper = np.where(np.abs(normals[:, :1]) < 0.9, [[1.0, 0, 0]], [[0, 1.0, 0]])
    u = np.cross(normals, helper)
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    v = np.cross(normals, u)
    angle = 2 * np.pi * np.arange(m) / m
    r = PATCH_SCALE * np.asarray(radii, float)[:, None, None]
    centre = points + PATCH_LIFT * np.asarray(radii, float)[:, None] * normals
    ring = centre[:, None, :] + r * (np.cos(angle)[None, :, None] * u[:, None, :]
                                     + np.sin(angle)[None, :, None] * v[:, None, :])  # fmt: skip
    verts = np.concatenate([centre, ring.reshape(-1, 3)])
    first = k + (m * np.arange(k))[:, None]
    j = np.arange(m)[None, :]
    tris = np.stack([np.repeat(np.arange(k)[:, None], m, 1), first + j, first + (j + 1) % m], -1)
    cells = np.column_stack([np.full(k * m, 3), tris.reshape(-1, 3)]).ravel()
    return pv.PolyData(verts, cells)


def node_tension(tensions: np.ndarray) -> np.ndarray:
    """(n,) a node's tension: the mean of its two segments' forces (one at the ends), N."""
    t = np.nan_to_num(np.asarray(tensions, float))
    return np.concatenate([[t[0]], 0.5 * (t[:-1] + t[1:]), [t[-1]]])


PROBE = (
    "import vtk; vtk.vtkLogger.SetStderrVerbosity(vtk.vtkLogger.VERBOSITY_ERROR)\n"
    "import pyvista as pv\n"
    "p = pv.Plotter(off_screen=True, window_size=(8, 8)); p.add_mesh(pv.Sphere())\n"
    "assert p.screenshot(None, return_img=True).std() > 0\n"
)
"""A child process that renders a sphere: whether VTK can render here."""
_probes: dict = {}


def start_probe() -> None:
    """Start asking :func:`rendering_works` in the background (it runs on another core)."""
    if "answer" not in _probes and "child" not in _probes:
        try:
            _probes["child"] = subprocess.Popen(
                [sys.executable, "-c", PROBE], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE
            )
        except OSError as exc:
            _probes["answer"] = f"the rendering probe failed ({exc.strerror})"


def rendering_works() -> str:
    """ "" when PyVista can render off screen here, else why not (one line).

    Asked once, in a child process: a VTK without an OpenGL it can use (no display, no
    EGL, no OSMesa) ends its process, which must not be the run's.
    """
    if "answer" not in _probes:
        _probes["answer"] = _probe_answer()
    return _probes["answer"]


def _probe_answer() -> str:
    try:
        import pyvista  # noqa: F401, PLC0415
    except ImportError:
        return "PyVista is not installed (pip install 'fibrewrap[demo]')"
    start_probe()
    child = _probes.pop("child", None)
    if child is None:
        return _probes.get("answer", "the rendering probe did not start")
    try:
        _, err = child.communicate(timeout=PROBE_TIMEOUT_S)
    except subprocess.TimeoutExpired:
        child.kill()
        child.communicate()
        return f"the rendering probe did not answer in {PROBE_TIMEOUT_S} s"
    if child.returncode != 0:
        last = (err.decode("utf-8", "replace").strip().splitlines() or [""])[-1]
        why = f": {last}" if last else ""
        return f"VTK cannot render off screen here (exit {child.returncode}{why})"
    return ""


def _pyvista():
    import vtk  # noqa: PLC0415

    vtk.vtkLogger.SetStderrVerbosity(vtk.vtkLogger.VERBOSITY_ERROR)  # no X warning headless
    import pyvista as pv  # noqa: PLC0415

    return pv


class Renderer:
    """One off-screen PyVista window that draws frames from fixed cameras.

    The bones are added once, in their own frames, and placed at each frame's poses; the
    fibres' tubes and the contact patches are replaced frame by frame.

    Parameters
    ----------
    size : (int, int)
        Width and height in pixels.
    centre : (3,) float
        The point every view looks at.
    half_height : float
        Half the height of the view, scene unit (parallel projection: the scale is
        ``size[1] / (2 * half_height)`` pixels a unit everywhere in the picture).
    bones : list of (vertices (v, 3), faces (f, 3))
        Every body's mesh in its own frame.
    multi_samples : int
        Samples a pixel (anti-aliasing): 4 for still pictures, 1 for the animation's
        many frames (a third of the time in software OpenGL).
    """

    def __init__(self, size, centre, half_height: float, bones, multi_samples: int = 4):
        self.pv = _pyvista()
        self.size = (int(size[0]), int(size[1]))
        self.centre = np.asarray(centre, float)
        self.half_height = float(half_height)
        theme = self.pv.themes.DocumentTheme()
        theme.multi_samples = int(multi_samples)
        self.plotter = self.pv.Plotter(off_screen=True, window_size=self.size, theme=theme)
        self.plotter.set_background(BACKGROUND)
        self.plotter.enable_parallel_projection()
        self.meshes = list(bones)
        self.bones = [self._bone(b, v, f) for b, (v, f) in enumerate(bones)]
        self.fibres: dict = {}  # (mode, fibre) -> actor
        self.patches = None
        self.actors: list = []  # extras of one frame (texts), removed by the next draw

    @property
    def pixels_per_unit(self) -> float:
        return self.size[1] / (2.0 * self.half_height)

    def _bone(self, b: int, verts, faces):
        faces = np.asarray(faces, np.int64)
        cells = np.column_stack([np.full(len(faces), 3), faces]).ravel()
        mesh = self.pv.PolyData(np.asarray(verts, float), cells)
        return self.plotter.add_mesh(
            mesh, color=BONE_COLOURS[b % len(BONE_COLOURS)], smooth_shading=True,
            specular=BONE_SPECULAR, ambient=BONE_AMBIENT, render=False,
        )  # fmt: skip

    def _place_bones(self, frame: Frame, ids: bool) -> None:
        for b, actor in enumerate(self.bones):
            actor.user_matrix = np.asarray(frame.poses[b], float)
            prop = actor.GetProperty()
            prop.SetColor(id_colour(b) if ids else _rgb(BONE_COLOURS[b % len(BONE_COLOURS)]))
            prop.SetLighting(not ids)
            # unlit, VTK still adds the ambient term: none, for the exact flat colour
            prop.SetAmbient(0.0 if ids else BONE_AMBIENT)
            prop.SetSpecular(0.0 if ids else BONE_SPECULAR)

    def _tube(self, frame: Frame, f: int):
        x = np.asarray(frame.nodes[f], float)
        if not np.all(np.isfinite(x)):
            return None  # a failed step: no fibre to draw
        line = self.pv.lines_from_points(x)
        line.point_data["tension"] = node_tension(frame.tensions[f])
        tube = line.tube(radius=float(np.mean(frame.radii[f])), n_sides=TUBE_SIDES)
        tube.point_data.active_scalars_name = "tension"
        return tube

    def _fibres(self, frame: Frame, mode: str, clim) -> None:
        """Tubes coloured by ``mode``: "fibre" (one colour each), "tension", or "ids" (black)."""
        for (m, _), actor in self.fibres.items():
            actor.SetVisibility(m == mode)
        for f in range(len(frame.nodes)):
            tube = self._tube(frame, f)
            actor = self.fibres.get((mode, f))
            if tube is None:
                if actor is not None:
                    actor.SetVisibility(False)
                continue
            if actor is not None:
                actor.mapper.SetInputData(tube)
                actor.SetVisibility(True)
                continue
            style = {"smooth_shading": True, "specular": 0.3, "render": False}
            if mode == "tension":
                style.update(scalars="tension", cmap=TENSION_CMAP, clim=clim, show_scalar_bar=False)
            elif mode == "ids":
                style = {"color": "black", "lighting": False, "render": False}
            else:
                style.update(color=FIBRE_COLOURS[f % len(FIBRE_COLOURS)])
            self.fibres[(mode, f)] = self.plotter.add_mesh(tube, **style)

    def _patches(self, frame: Frame, show: bool) -> None:
        mesh = patch_mesh(*frame.patches) if show else None
        if mesh is None:
            if self.patches is not None:
                self.patches.SetVisibility(False)
            return
        if self.patches is None:
            self.patches = self.plotter.add_mesh(mesh, color=PATCH_COLOUR, lighting=False,
                                                 render=False)  # fmt: skip
        else:
            self.patches.mapper.SetInputData(mesh)
        self.patches.SetVisibility(True)

    def draw(self, frame: Frame, colour_by: str = "fibre", clim=(0.0, 1.0)) -> None:
        """Put ``frame`` on screen: bones, contact patches and fibres (by fibre or tension)."""
        self._clear()
        self._place_bones(frame, ids=False)
        self._patches(frame, show=True)
        self._fibres(frame, colour_by, clim)

    def draw_ids(self, frame: Frame) -> None:
        """Put ``frame`` on screen in flat colours: body b as ``id_colour(b)``, fibres black.

        What :meth:`shot` then takes says which body each pixel shows (:func:`label_points`).
        """
        self._clear()
        self._place_bones(frame, ids=True)
        self._patches(frame, show=False)
        self._fibres(frame, "ids", None)

    def _clear(self) -> None:
        for actor in self.actors:
            self.plotter.remove_actor(actor, render=False)
        self.actors = []

    def shot(self, view: View) -> np.ndarray:
        """(height, width, 3) uint8: the picture from ``view``."""
        d = np.asarray(view.direction, float)
        position = tuple(self.centre + 10.0 * self.half_height * d)
        self.plotter.camera_position = [position, tuple(self.centre), tuple(view.up)]
        self.plotter.camera.parallel_scale = self.half_height
        self.plotter.renderer.ResetCameraClippingRange()
        return self._read_pixels()

    def _read_pixels(self) -> np.ndarray:
        """Render once and read the window back: (height, width, 3) uint8, top row first."""
        from vtkmodules.util.numpy_support import vtk_to_numpy  # noqa: PLC0415
        from vtkmodules.vtkRenderingCore import vtkWindowToImageFilter  # noqa: PLC0415

        self.plotter.ren_win.Render()  # (Plotter.render does nothing before show)
        grab = vtkWindowToImageFilter()
        grab.SetInput(self.plotter.ren_win)
        grab.SetInputBufferTypeToRGB()
        grab.ReadFrontBufferOff()
        grab.ShouldRerenderOff()
        grab.Update()
        image = grab.GetOutput()
        w, h, _ = image.GetDimensions()
        pixels = vtk_to_numpy(image.GetPointData().GetScalars()).reshape(h, w, -1)
        return np.ascontiguousarray(pixels[::-1, :, :3])

    def to_pixels(self, view: View, points) -> np.ndarray:
        """(k, 2) pixel coordinates (x right, y down) of world ``points`` (k, 3) in ``view``."""
        d = np.asarray(view.direction, float)
        up = np.asarray(view.up, float)
        up = up - (up @ d) * d
        up /= np.linalg.norm(up)
        right = np.cross(up, d)
        rel = np.asarray(points, float) - self.centre
        s = self.pixels_per_unit
        return np.column_stack(
            [0.5 * self.size[0] + s * rel @ right, 0.5 * self.size[1] - s * rel @ up]
        )

    def close(self) -> None:
        self.plotter.close()


def framing(frames) -> tuple[np.ndarray, float]:
    """(centre (3,), half-height): one view of the fibres over all ``frames``, with margin."""
    pts = np.concatenate([np.asarray(x, float) for fr in frames for x in fr.nodes])
    pts = pts[np.all(np.isfinite(pts), axis=1)]
    if not len(pts):  # no step converged: the bodies' origins
        pts = np.asarray(frames[0].poses, float)[:, :3, 3]
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    return 0.5 * (lo + hi), FRAME_MARGIN * 0.5 * float(np.max(hi - lo)) + 1e-9


def id_colour(b: int) -> tuple[float, float, float]:
    """The flat colour of body ``b`` in :meth:`Renderer.draw_ids` (never white or black)."""
    return ((b + 1) * ID_STEP / 255.0, 0.5, 0.25)


def label_points(picture: np.ndarray, n_bodies: int, min_px: float = LABEL_MIN_PX,
                 keep_out=None) -> list:  # fmt: skip
    """Where to write each body's name: the most interior pixel of the part of it seen.

    Parameters
    ----------
    picture : (h, w, 3) uint8
        A shot after :meth:`Renderer.draw_ids`.
    n_bodies : int
    min_px : float
        How far (pixels) from any edge of its visible part a name must stand.
    keep_out : (x0, y0, x1, y1) float or None
        A box, in fractions of the picture's width and height (y down), where no name
        stands (the scale bar's corner).

    Returns
    -------
    list of (body, (x, y) pixels)
        For the bodies seen over at least ``min_px`` pixels around a point (the label
        stands on the bone, clear of the fibres).
    """
    from scipy.ndimage import distance_transform_edt  # noqa: PLC0415

    out = []
    red = picture[:, :, 0].astype(int)
    green = picture[:, :, 1].astype(int)
    free = np.ones(red.shape, bool)
    if keep_out is not None:
        h, w = red.shape
        x0, y0, x1, y1 = keep_out
        free[int(y0 * h) : int(np.ceil(y1 * h)), int(x0 * w) : int(np.ceil(x1 * w))] = False
    for b in range(n_bodies):
        want = np.rint(np.array(id_colour(b)) * 255).astype(int)
        mask = (np.abs(red - want[0]) <= ID_TOLERANCE) & (np.abs(green - want[1]) <= ID_TOLERANCE)
        mask &= free
        if not mask.any():
            continue
        depth = distance_transform_edt(np.pad(mask, 1))[1:-1, 1:-1]
        y, x = np.unravel_index(int(np.argmax(depth)), depth.shape)
        if depth[y, x] >= min_px:
            out.append((b, np.array([float(x), float(y)])))
    return out


def nice_length(target: float) -> float:
    """The largest 1, 2 or 5 times a power of ten that is at most ``target`` (> 0)."""
    power = 10.0 ** np.floor(np.log10(target))
    return max(m * power for m in (1.0, 2.0, 5.0) if m * power <= target)
