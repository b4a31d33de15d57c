"""Offscreen rendering of a LIBERO scene with our own MuJoCo context, tuned for CPU (llvmpipe).

robosuite's camera observables render every camera with 4x MSAA and two 4096² shadow maps. We
render instead with one EGL context per process and a render-only copy of the model whose
quality knobs are set from `RenderOptions`. On llvmpipe the cost is linear in the number of
triangles drawn (~300k in a LIBERO scene), so the biggest lever is `mesh_detail`: visual meshes are
simplified by vertex clustering in the render copy only (physics and collision meshes untouched).

Images are returned upright (row 0 = top of the scene), so `CameraModel.project` of a world point
lands on the pixel where that point is drawn.
"""

from __future__ import annotations

import atexit
import copy
import os
import weakref
from dataclasses import dataclass

import numpy as np

from etts.types import CameraModel

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("PYOPENGL_PLATFORM", os.environ["MUJOCO_GL"])

EGL_HINT = (
    "LIBERO renders offscreen with EGL (MUJOCO_GL=egl). Install Mesa's EGL (CPU rendering with "
    "llvmpipe): `apt-get install libegl1 libegl-mesa0 libgl1-mesa-dri libgles2`, or use OSMesa with "
    "`apt-get install libosmesa6` and MUJOCO_GL=osmesa."
)

try:
    import mujoco
except ModuleNotFoundError:  # mujoco itself missing: the caller names the extra to install
    raise
except (ImportError, OSError, AttributeError) as _e:  # a missing libEGL surfaces as PyOpenGL's AttributeError
    raise RuntimeError(f"cannot load MuJoCo's GL backend ({type(_e).__name__}: {_e}). {EGL_HINT}") from _e


@dataclass(frozen=True)
class RenderOptions:
    """Render quality knobs (see `docs/libero.md` for what each one costs).

    Attributes:
        msaa: offscreen multisample count (MuJoCo `offsamples`; LIBERO default 4).
        shadow_size: shadow map size in texels, 0 disables shadow maps (LIBERO default 4096).
        shadows: MuJoCo's shadow render flag.
        reflections: MuJoCo's reflection render flag.
        skybox: MuJoCo's skybox render flag.
        mesh_detail: fraction of mesh faces kept by vertex clustering (1.0 = original meshes).
    """

    msaa: int = 0
    shadow_size: int = 0
    shadows: bool = False
    reflections: bool = False
    skybox: bool = False
    mesh_detail: float = 1.0


def make_gl_context(width: int, height: int):
    """Creates and binds an offscreen GL context, or raises RuntimeError saying what to install."""
    backend = os.environ.get("MUJOCO_GL", "egl").lower()
    try:
        if backend == "osmesa":
            from mujoco.osmesa import GLContext
        else:
            from mujoco.egl import GLContext
        ctx = GLContext(width, height)
        ctx.make_current()
    except Exception as e:  # ImportError, OSError, RuntimeError, EGLError depending on what is missing
        raise RuntimeError(f"cannot create an offscreen GL context ({type(e).__name__}: {e}). {EGL_HINT}") from e
    return ctx


def simplify_meshes(model: mujoco.MjModel, detail: float, min_faces: int = 200) -> None:
    """Simplifies every mesh of `model` in place to about `detail` of its faces; faces keep original vertices.

    Vertex clustering: vertices are snapped to a grid, each cell is represented by its vertex
    nearest the cell mean, triangles whose corners collapse are dropped and the survivors are
    written to the front of the mesh's face range (`mesh_facenum` shrinks). The cell size is set
    from the surface area for the target face count and corrected once. Normals and texture
    coordinates come from a corner where the representative vertex was used.
    """
    if detail >= 1.0:
        return
    is_mesh = model.geom_type == mujoco.mjtGeom.mjGEOM_MESH
    drawn = set(model.geom_dataid[is_mesh & (model.geom_group != 0)].tolist())  # group 0: collision, hidden
    for mid in sorted(drawn):
        nface = int(model.mesh_facenum[mid])
        if nface <= min_faces:
            continue
        fa, va, nv = int(model.mesh_faceadr[mid]), int(model.mesh_vertadr[mid]), int(model.mesh_vertnum[mid])
        faces = model.mesh_face[fa : fa + nface].astype(np.int64)
        verts = model.mesh_vert[va : va + nv].astype(np.float64)
        target = max(min_faces, int(nface * detail))
        tri = verts[faces]
        area = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1).sum()
        cell = max(np.sqrt(2.0 * area / target), 1e-6)
        out = _collapse(faces, verts, cell)
        if len(out) > 1.2 * target:  # one correction: face count scales about as 1/cell²
            out = _collapse(faces, verts, cell * np.sqrt(len(out) / target))
        if len(out) < 4 or len(out) >= nface:
            continue
        corner_norm = np.zeros(nv, np.int64)
        corner_norm[faces.ravel()] = model.mesh_facenormal[fa : fa + nface].ravel()
        k = len(out)
        if model.mesh_texcoordnum[mid] > 0:
            corner_tex = np.zeros(nv, np.int64)
            corner_tex[faces.ravel()] = model.mesh_facetexcoord[fa : fa + nface].ravel()
            model.mesh_facetexcoord[fa : fa + k] = corner_tex[out]
        model.mesh_face[fa : fa + k] = out
        model.mesh_facenormal[fa : fa + k] = corner_norm[out]
        model.mesh_facenum[mid] = k


def _collapse(faces: np.ndarray, verts: np.ndarray, cell: float) -> np.ndarray:
    """Faces (K, 3) over representative vertices after clustering on a grid of size `cell`."""
    rep = _cluster(verts, cell)
    new = rep[faces]
    keep = (new[:, 0] != new[:, 1]) & (new[:, 1] != new[:, 2]) & (new[:, 0] != new[:, 2])
    _, first = np.unique(np.sort(new[keep], axis=1), axis=0, return_index=True)
    return new[np.flatnonzero(keep)[np.sort(first)]]


def _cluster(verts: np.ndarray, cell: float) -> np.ndarray:
    """Maps each vertex to the index of its grid cell's representative vertex."""
    grid = np.floor((verts - verts.min(0)) / cell).astype(np.int64)
    _, inv = np.unique(grid, axis=0, return_inverse=True)
    inv = inv.ravel()
    ncell = int(inv.max()) + 1
    mean = np.zeros((ncell, 3))
    np.add.at(mean, inv, verts)
    mean /= np.bincount(inv, minlength=ncell)[:, None]
    dist = np.linalg.norm(verts - mean[inv], axis=1)
    order = np.lexsort((dist, inv))
    first = order[np.r_[True, inv[order][1:] != inv[order][:-1]]]
    rep_of_cell = np.empty(ncell, np.int64)
    rep_of_cell[inv[first]] = first
    return rep_of_cell[inv]


class SceneRenderer:
    """Renders named cameras of a live `MjModel`/`MjData` pair to upright RGB (and depth).

    Args:
        model: the simulation model (not modified).
        data: the simulation data, read at each `render` call.
        width: image width in pixels.
        height: image height in pixels.
        options: render quality knobs.
    """

    def __init__(
        self, model: mujoco.MjModel, data: mujoco.MjData, width: int, height: int, options: RenderOptions
    ) -> None:
        self.model, self.data = model, data
        self.width, self.height = width, height
        self.options = options
        self._ctx = make_gl_context(width, height)
        # Free before EGL's own atexit terminate (atexit runs LIFO), or GLContext.__del__ complains.
        atexit.register(_close_if_alive, weakref.ref(self))
        render_model = copy.copy(model)
        render_model.vis.quality.offsamples = options.msaa
        render_model.vis.quality.shadowsize = options.shadow_size
        render_model.vis.global_.offwidth = max(width, render_model.vis.global_.offwidth)
        render_model.vis.global_.offheight = max(height, render_model.vis.global_.offheight)
        simplify_meshes(render_model, options.mesh_detail)
        self.faces_drawn = int(render_model.mesh_facenum.sum())
        self._con = mujoco.MjrContext(render_model, mujoco.mjtFontScale.mjFONTSCALE_150)
        mujoco.mjr_setBuffer(mujoco.mjtFramebuffer.mjFB_OFFSCREEN, self._con)
        self._scn = mujoco.MjvScene(model, maxgeom=2000)
        self._opt = mujoco.MjvOption()
        self._opt.geomgroup[0] = 0  # collision geoms (robosuite's render_collision_mesh=False)
        self._cam = mujoco.MjvCamera()
        self._cam.type = mujoco.mjtCamera.mjCAMERA_FIXED
        self._pert = mujoco.MjvPerturb()
        self._rect = mujoco.MjrRect(0, 0, width, height)
        self._rgb = np.empty((height, width, 3), np.uint8)
        self._depth = np.empty((height, width), np.float32)

    def camera_id(self, name: str) -> int:
        cid = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_CAMERA, name)
        if cid < 0:
            names = [mujoco.mj_id2name(self.model, mujoco.mjtObj.mjOBJ_CAMERA, i) for i in range(self.model.ncam)]
            raise KeyError(f"unknown camera {name!r} (cameras: {', '.join(n for n in names if n)})")
        return cid

    def _draw(self, cam_id: int, segmentation: bool = False) -> None:
        self._ctx.make_current()
        self._cam.fixedcamid = cam_id
        mujoco.mjv_updateScene(
            self.model, self.data, self._opt, self._pert, self._cam, mujoco.mjtCatBit.mjCAT_ALL, self._scn
        )
        flags = self._scn.flags
        flags[mujoco.mjtRndFlag.mjRND_SHADOW] = int(self.options.shadows)
        flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = int(self.options.reflections)
        flags[mujoco.mjtRndFlag.mjRND_SKYBOX] = int(self.options.skybox)
        flags[mujoco.mjtRndFlag.mjRND_SEGMENT] = int(segmentation)
        flags[mujoco.mjtRndFlag.mjRND_IDCOLOR] = int(segmentation)
        mujoco.mjr_render(self._rect, self._scn, self._con)

    def render(self, cam_id: int, depth: bool = False) -> tuple[np.ndarray, np.ndarray | None]:
        """Returns (upright HxWx3 uint8 RGB, upright HxW depth in metres or None)."""
        self._draw(cam_id)
        mujoco.mjr_readPixels(self._rgb, self._depth if depth else None, self._rect, self._con)
        rgb = self._rgb[::-1].copy()  # GL rows run bottom-up
        if not depth:
            return rgb, None
        extent = self.model.stat.extent
        near, far = self.model.vis.map.znear * extent, self.model.vis.map.zfar * extent
        z = self._depth[::-1].astype(np.float64)
        return rgb, (near / (1.0 - z * (1.0 - near / far))).astype(np.float32)

    def segment(self, cam_id: int) -> np.ndarray:
        """Returns an upright HxW int32 image of geom ids (-1 where no geom is drawn)."""
        self._draw(cam_id, segmentation=True)
        mujoco.mjr_readPixels(self._rgb, None, self._rect, self._con)
        packed = self._rgb[::-1].astype(np.int64)
        segid = packed[..., 0] + (packed[..., 1] << 8) + (packed[..., 2] << 16)
        lut = np.full(self._scn.ngeom + 1, -1, np.int32)
        for i in range(self._scn.ngeom):
            g = self._scn.geoms[i]
            if g.segid >= 0 and g.objtype == mujoco.mjtObj.mjOBJ_GEOM:
                lut[g.segid + 1] = g.objid
        segid[segid >= len(lut)] = 0
        return lut[segid]

    def camera_model(self, cam_id: int, depth: np.ndarray | None = None) -> CameraModel:
        """The pinhole model of camera `cam_id` at the current state (OpenCV axes, upright pixels)."""
        return camera_model(self.model, self.data, cam_id, self.width, self.height, depth)

    def close(self) -> None:
        if getattr(self, "_con", None) is not None:
            self._ctx.make_current()
            self._con.free()
            self._con = None
            self._ctx.free()


def _close_if_alive(ref: weakref.ref) -> None:
    renderer = ref()
    if renderer is not None:
        renderer.close()


def camera_model(
    model: mujoco.MjModel, data: mujoco.MjData, cam_id: int, width: int, height: int, depth: np.ndarray | None = None
) -> CameraModel:
    """Intrinsics from `cam_fovy`, extrinsics (world -> camera, x right, y down, z forward)."""
    fovy = np.deg2rad(model.cam_fovy[cam_id])
    f = 0.5 * height / np.tan(0.5 * fovy)
    intrinsics = np.array([[f, 0.0, width / 2.0], [0.0, f, height / 2.0], [0.0, 0.0, 1.0]])
    cam_to_world = data.cam_xmat[cam_id].reshape(3, 3)  # columns: MuJoCo camera axes (x right, y up, -z view)
    rot = np.diag([1.0, -1.0, -1.0]) @ cam_to_world.T
    extrinsics = np.eye(4)
    extrinsics[:3, :3] = rot
    extrinsics[:3, 3] = -rot @ data.cam_xpos[cam_id]
    return CameraModel(intrinsics=intrinsics, extrinsics=extrinsics, depth=depth)
