"""Scene sampling per regime: camera, lights, image look, environment and object placement.

`sample_scene(regime, rng, width, height, allow_novel)` draws one scene. Objects are placed one
at a time; each is built once (its composite and size), then up to `PLACE_TRIES` poses are
tried until one (a) does not overlap any earlier object on the same support nor an obstacle
(footprints, separating-axis test, with a margin: objects never interpenetrate), (b) stays in
its region (room walls, table top, a support's top), (c) has every cuboid corner in front of
the camera (z > MIN_Z of the regime), (d) projects a cuboid envelope that meets the image and is
at least MIN_H_FRAC x image height tall and (e) covers, drawn alone, at least MIN_PIXELS pixel
centres of the image (scaled with the image area), so every annotated object is in the picture.
Objects may be truncated by the image border and occluded by each other (even completely);
both are measured from the render, not assumed.
"""

from __future__ import annotations

import numpy as np

from ..geometry.box import LOCAL_SIGNS, Box3D
from ..geometry.camera import Camera
from ..geometry.project import projected_envelope
from . import raster
from .catalog import CategorySpec, Composite, build_composite, regime_specs
from .env import (
    RoomLayout,
    StreetLayout,
    TableLayout,
    build_room,
    build_street,
    build_tabletop,
    sample_room_layout,
    sample_street_layout,
    sample_table_layout,
)
from .materials import Materials
from .mesh import Mesh
from .scene import Light, Look, PlacedObject, Scene, camera_rotation, footprint_of, pose_on_plane

PLACE_TRIES = 12
MIN_Z = {"street": 1.0, "room": 0.4, "tabletop": 0.12}
MIN_H_FRAC = {"street": 0.025, "room": 0.04, "tabletop": 0.06}
MIN_PIXELS = 30  # pixel centres the object's own silhouette must cover inside a 640 x 480 image
N_OBJECTS = {"street": (4, 15), "room": (3, 9), "tabletop": (1, 5)}
# focal length range (pixels at 640 px width), camera height (m), pitch down (deg), roll sigma (deg)
CAMERAS = {
    "street": ((360.0, 520.0), (1.45, 1.8), (-1.0, 1.5), 0.4),  # KITTI ~370 at 640 px, nuScenes ~510
    "room": ((470.0, 600.0), (1.1, 1.6), (5.0, 22.0), 1.0),  # Kinect / iPad-like
    "tabletop": ((560.0, 720.0), (0.25, 0.6), (25.0, 55.0), 2.0),  # phone camera, looking down
}


def sample_camera(regime: str, rng: np.random.Generator, width: int, height: int):
    """Per-image intrinsics and the camera's height, pitch and roll (radians)."""
    (f0, f1), (h0, h1), (p0, p1), roll_sd = CAMERAS[regime]
    f = rng.uniform(f0, f1) * width / 640.0
    cx = (width - 1) / 2 + rng.normal(0, 0.01 * width)
    cy = (height - 1) / 2 + rng.normal(0, 0.01 * height)
    K = np.array([[f, 0.0, cx], [0.0, f, cy], [0.0, 0.0, 1.0]])
    pitch = np.deg2rad(rng.uniform(p0, p1))
    roll = np.deg2rad(np.clip(rng.normal(0, roll_sd), -2 * roll_sd, 2 * roll_sd))
    return Camera(np.round(K, 6), width, height), float(rng.uniform(h0, h1)), pitch, roll


def sample_light(regime: str, rng: np.random.Generator, cam_w: np.ndarray, extent: float) -> Light:
    """Street: a sun at a random azimuth/elevation and sky ambient; indoors: a ceiling point light,
    ambient and a weak directional fill (a window)."""
    az, el = rng.uniform(0, 2 * np.pi), np.deg2rad(rng.uniform(15, 70) if regime == "street" else rng.uniform(30, 80))
    sun_dir = np.array([np.cos(el) * np.cos(az), -np.sin(el), np.cos(el) * np.sin(az)])  # towards the light
    if regime == "street":
        overcast = rng.random() < 0.3
        sun = rng.uniform(0.3, 0.6) if overcast else rng.uniform(1.0, 1.6)
        amb = rng.uniform(0.5, 0.7) if overcast else rng.uniform(0.3, 0.45)
        return Light(
            np.array([0.9, 0.95, 1.05]) * amb, sun_dir, np.array([1.05, 1.0, 0.9]) * sun, np.zeros(3), np.zeros(3), 1.0
        )
    warm = np.array([1.05, 1.0, 0.88]) * rng.uniform(0.9, 1.1)
    point = np.array(
        [rng.uniform(-0.5, 0.5) * extent, cam_w[1] - rng.uniform(0.3, 1.2), rng.uniform(0.3, 0.8) * extent]
    )
    return Light(
        warm * rng.uniform(0.3, 0.45),
        sun_dir,
        np.ones(3) * rng.uniform(0.1, 0.35),
        point,
        warm * rng.uniform(0.9, 1.5),
        extent,
    )


def sample_look(regime: str, rng: np.random.Generator, light: Light) -> Look:
    """Exposure with white balance, blur, vignette, noise, and the sky / fog (street only)."""
    gain = rng.uniform(0.75, 1.35) * np.clip(rng.normal(1.0, 0.04, 3), 0.9, 1.1)
    if regime == "street":
        bright = float(light.sun_rgb.mean()) > 0.7
        horizon = np.array([0.75, 0.8, 0.85]) if bright else np.array([0.6, 0.62, 0.65])
        zenith = np.array([0.25, 0.42, 0.8]) if bright else np.array([0.45, 0.47, 0.5])
        sky = np.concatenate(
            [
                horizon * rng.uniform(0.85, 1.1),
                zenith * rng.uniform(0.8, 1.1),
                [rng.uniform(150, 500), rng.uniform(0.0, 0.9)],
            ]
        )
    else:
        sky = np.concatenate([np.full(3, 0.3), np.full(3, 0.3), [0.0, 0.0]])
    noise_offset = (int(rng.integers(512)), int(rng.integers(512)))
    return Look(
        gain,
        float(rng.uniform(0.45, 0.8)),
        float(rng.uniform(0.05, 0.3)),
        float(rng.uniform(1.0, 3.5)),
        noise_offset,
        sky,
    )


def sample_scene(regime: str, rng: np.random.Generator, width: int, height: int, allow_novel: bool) -> Scene:
    """One scene of the regime; novel categories may appear only when allow_novel (val/test)."""
    cam, cam_h, pitch, roll = sample_camera(regime, rng, width, height)
    mats = Materials()
    cam_w = np.array([0.0, -cam_h, 0.0])
    region, builder, extent = sample_environment(regime, rng, mats)
    light = sample_light(regime, rng, cam_w, extent)
    scene = Scene(
        regime,
        cam,
        camera_rotation(pitch, roll),
        cam_w,
        builder.build(to_local=False),
        mats,
        light,
        sample_look(regime, rng, light),
    )
    if isinstance(region, StreetLayout):
        scene.obstacles = list(region.obstacles)
    place_objects(scene, rng, region, regime_specs(regime, allow_novel))
    scene.finalise()
    drop_hidden(scene)
    return scene


def drop_hidden(scene: Scene) -> None:
    """Leave out objects that other objects hide completely (no pixel of theirs would be drawn,
    so the picture is the same without them), unless they carry another object; the number is
    kept in scene.hidden_dropped and reported in the image record."""
    if not scene.objects:
        return
    cam = scene.camera
    meshes = [o.comp.mesh.transformed(o.box.R, o.box.center) for o in scene.objects]
    owner = np.concatenate([np.full(m.n_tris, k, np.int32) for k, m in enumerate(meshes)])
    sx, sy, iz = raster.project(Mesh.concat(meshes).verts, cam.fx, cam.fy, cam.cx, cam.cy)
    invz, tid = np.zeros((cam.height, cam.width)), np.full((cam.height, cam.width), -1, np.int32)
    raster.rasterize(sx, sy, iz, cam.height, cam.width, invz, tid, np.zeros((cam.height, cam.width, 2), np.float32))
    count, _ = raster.object_stats(tid, owner, len(scene.objects))
    carriers = {o.support for o in scene.objects}
    keep = [k for k in range(len(scene.objects)) if count[k] > 0 or k in carriers]
    remap = {old: new for new, old in enumerate(keep)}
    scene.hidden_dropped = len(scene.objects) - len(keep)
    scene.objects = [scene.objects[k] for k in keep]
    for o in scene.objects:
        o.support = remap.get(o.support, -1)


def sample_environment(regime: str, rng, mats: Materials):
    """The regime's layout (road / room / table), its environment mesh builder and a size scale."""
    if regime == "street":
        lay = sample_street_layout(rng)
        return lay, build_street(rng, lay, mats), 30.0
    if regime == "room":
        lay = sample_room_layout(rng)
        return lay, build_room(rng, lay, mats), lay.depth
    lay = sample_table_layout(rng)
    return lay, build_tabletop(rng, lay, mats), 2.0


def place_objects(scene: Scene, rng, region, specs: list[CategorySpec]) -> None:
    """Draw the object count and categories, then place supports first, then the rest."""
    lo, hi = N_OBJECTS[scene.regime]
    n = int(rng.integers(lo, hi))
    weights = np.array([c.weight for c in specs])
    picks = [specs[i] for i in rng.choice(len(specs), size=n, p=weights / weights.sum())]
    order = {"wall": 0, "lane": 0, "free": 1, "walk": 1, "edge": 1, "table": 1, "support": 2}
    picks.sort(key=lambda c: order[c.placement])  # stable: supports exist before what stands on them
    for cat in picks:
        comp = build_composite(cat, rng, scene.materials)
        for _ in range(PLACE_TRIES):
            obj = propose(scene, rng, region, comp)
            if obj is not None and acceptable(scene, region, obj):
                scene.objects.append(obj)
                break


def propose(scene: Scene, rng, region, comp: Composite) -> PlacedObject | None:
    """One candidate pose for comp according to its category's placement mode."""
    cat = comp.category
    tilt = tuple(np.deg2rad(rng.uniform(-cat.max_tilt_deg, cat.max_tilt_deg, 2)))
    if isinstance(region, StreetLayout):
        x, z, yaw = street_spot(rng, region, comp)
        plane_y, support = 0.0, -1
    elif isinstance(region, RoomLayout):
        spot = room_spot(scene, rng, region, comp)
        if spot is None:
            return None
        x, z, yaw, plane_y, support = spot
    else:
        x, z, yaw = table_spot(scene, rng, comp)
        plane_y, support = 0.0, -1
    R_w, t_w = pose_on_plane(comp, x, z, yaw, plane_y, tilt)
    return PlacedObject(comp, R_w, t_w, yaw, footprint_of(comp.dims, R_w, t_w, yaw), support)


def street_spot(rng, lay: StreetLayout, comp: Composite) -> tuple[float, float, float]:
    """x, z, yaw on the road: vehicles in lanes / parked, people on sidewalks or crossing,
    bikes and road furniture near the road edges."""
    cat, l = comp.category, comp.dims[2]
    mode = cat.placement
    z = 3.0 + l / 2 + 57.0 * rng.random() ** 1.6
    if mode == "lane":
        if lay.parking and rng.random() < 0.3 and l < 7:
            x, d = lay.parking[int(rng.integers(len(lay.parking)))], (1 if rng.random() < 0.5 else -1)
        elif rng.random() < 0.08:
            return rng.uniform(*lay.road), rng.uniform(12, 45), rng.choice([0.0, np.pi]) + rng.normal(0, 0.15)
        else:
            x, d = lay.lanes[int(rng.integers(len(lay.lanes)))]
        yaw = (-np.pi / 2 if d > 0 else np.pi / 2) + rng.normal(0, 0.05)
        return x + rng.normal(0, 0.3), z, yaw
    if mode == "walk":
        if rng.random() < 0.25:
            x = rng.uniform(*lay.road)
        else:
            a, c = lay.walk[int(rng.integers(2))]
            x = rng.uniform(a + 0.4, c - 0.4)
        return x, min(z, 45.0), rng.uniform(-np.pi, np.pi)
    edge = lay.road[0] + 0.9 if rng.random() < 0.5 else lay.road[1] - 0.9
    if cat.name in ("cyclist", "motorcycle"):  # riding with the traffic of their side
        yaw = -np.pi / 2 if edge > 0 else np.pi / 2
    elif cat.name == "traffic cone":
        yaw = rng.uniform(-np.pi, np.pi)
    else:  # barriers, parked bicycles: roughly along the road
        yaw = rng.choice([-np.pi / 2, np.pi / 2]) + rng.normal(0, 0.3)
    return edge + rng.normal(0, 0.5), min(z, 50.0), float(yaw + rng.normal(0, 0.05))


def floor_point_in_view(scene: Scene, rng, u_range=(-0.15, 1.15), v_range=(0.45, 1.1), plane_y: float = 0.0):
    """A point (x, z) of the plane y = plane_y seen through a random pixel (fractions of W, H)."""
    cam = scene.camera
    u = rng.uniform(*u_range) * cam.width
    v = rng.uniform(*v_range) * cam.height
    ray = scene.R_wc @ cam.backproject(np.array([u, v]), 1.0)  # world direction
    if ray[1] <= 1e-3:
        return None
    s = (plane_y - scene.cam_w[1]) / ray[1]
    p = scene.cam_w + s * ray
    return float(p[0]), float(p[2])


def room_spot(scene: Scene, rng, lay: RoomLayout, comp: Composite):
    """x, z, yaw, plane_y, support index for furniture against a wall, free-standing, or on a support."""
    cat = comp.category
    w, h, l = comp.dims
    if cat.placement == "wall":
        wall = int(rng.integers(3))
        gap = rng.uniform(0.01, 0.06)
        if wall == 0:  # back wall, front faces the camera (-z)
            x = rng.uniform(-lay.left + w / 2, lay.right - w / 2) if lay.left + lay.right > w else 0.0
            return x, lay.depth - l / 2 - gap, np.pi / 2 + rng.normal(0, 0.03), 0.0, -1
        z = rng.uniform(0.5 + w / 2, max(lay.depth - w / 2, 0.6 + w / 2))
        if wall == 1:
            return -lay.left + l / 2 + gap, z, rng.normal(0, 0.03), 0.0, -1
        return lay.right - l / 2 - gap, z, np.pi + rng.normal(0, 0.03), 0.0, -1
    if cat.placement == "support":
        return support_spot(scene, rng, comp)
    p = floor_point_in_view(scene, rng)
    if p is None:
        return None
    return p[0], p[1], rng.uniform(-np.pi, np.pi), 0.0, -1


def support_spot(scene: Scene, rng, comp: Composite):
    """A spot on the top of a random support object, facing roughly towards the camera."""
    supports = [i for i, o in enumerate(scene.objects) if o.comp.category.support and o.support < 0]
    if not supports:
        return None
    k = supports[int(rng.integers(len(supports)))]
    sup = scene.objects[k]
    fp = sup.footprint
    a, c = rng.uniform(-1, 1, 2) * np.maximum(fp.half - 0.1, 0.0)
    xz = fp.centre + a * fp.axes[0] + c * fp.axes[1]
    to_cam = scene.cam_w[[0, 2]] - xz
    yaw = float(np.arctan2(-to_cam[1], to_cam[0]) + rng.normal(0, 0.35))
    return float(xz[0]), float(xz[1]), yaw, sup.top_y(), k


def table_spot(scene: Scene, rng, comp: Composite) -> tuple[float, float, float]:
    """x, z, yaw on the table: the first object near the image centre (the hero), others anywhere."""
    hero = not scene.objects
    p = floor_point_in_view(scene, rng, (0.3, 0.7) if hero else (-0.1, 1.1), (0.35, 0.75) if hero else (0.2, 1.1))
    if p is None:
        p = (0.0, 0.5)
    return p[0], p[1], float(rng.uniform(-np.pi, np.pi))


def acceptable(scene: Scene, region, obj: PlacedObject) -> bool:
    """No overlap, inside its region, fully in front of the camera, and visible and large enough."""
    margin = 0.02 if scene.regime == "tabletop" else 0.1
    for other in scene.objects:
        if other.support == obj.support and other.footprint.overlaps(obj.footprint, margin):
            return False
    if any(o.overlaps(obj.footprint, margin) for o in scene.obstacles):
        return False
    if not in_region(scene, region, obj):
        return False
    return in_view(scene, obj)


def in_region(scene: Scene, region, obj: PlacedObject) -> bool:
    """Footprint inside its support's top, the room's floor or the table top (streets: anywhere)."""
    if obj.support >= 0:
        return scene.objects[obj.support].footprint.contains(obj.footprint, 0.01)
    if isinstance(region, RoomLayout):
        return region.floor().contains(obj.footprint, 0.005)
    if isinstance(region, TableLayout):
        return region.top().contains(obj.footprint, 0.005)
    return True


def in_view(scene: Scene, obj: PlacedObject) -> bool:
    """Every corner beyond MIN_Z and a projected envelope that meets the image, tall enough."""
    w, h, l = obj.comp.dims
    corners_w = (LOCAL_SIGNS * [l / 2, h / 2, w / 2]) @ obj.R_w.T + obj.t_w
    if scene.to_cam(corners_w)[:, 2].min() <= MIN_Z[scene.regime]:
        return False
    cam = scene.camera
    box = Box3D(scene.to_cam(obj.t_w), obj.comp.dims, scene.R_cw @ obj.R_w)
    env = projected_envelope(box, cam)
    if env is None or env[2] < 0 or env[0] > cam.width - 1 or env[3] < 0 or env[1] > cam.height - 1:
        return False
    if min(env[2], cam.width - 1) - max(env[0], 0) < 2:
        return False
    if env[3] - env[1] < MIN_H_FRAC[scene.regime] * cam.height:
        return False
    return silhouette_pixels(obj, box, env, cam) >= MIN_PIXELS * cam.width * cam.height / (640 * 480)


def silhouette_pixels(obj: PlacedObject, box: Box3D, env: np.ndarray, cam: Camera) -> int:
    """Pixel centres inside the image that the object alone covers (its mesh, not its cuboid:
    a cuboid corner can reach into the image while the object itself stays outside)."""
    verts = obj.comp.mesh.transformed(box.R, box.center).verts
    sx, sy, _ = raster.project(verts, cam.fx, cam.fy, cam.cx, cam.cy)
    j0, i0 = max(int(np.floor(env[0])), 0), max(int(np.floor(env[1])), 0)
    j1, i1 = min(int(np.ceil(env[2])), cam.width - 1), min(int(np.ceil(env[3])), cam.height - 1)
    mask = raster.coverage(sx, sy, 0, len(sx), float(j0), float(i0), 1.0, i1 - i0 + 1, j1 - j0 + 1)
    return int(mask.sum())
