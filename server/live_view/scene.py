"""The viser scene of the live view: the lab (flight volume, floor, reference, trail, quadrotor)
and the satellite group (the target's LVLH frame, the satellite's own track and body, the
quadrotor's track mapped back), the data they are drawn from, and the camera that frames them.

Conventions come from the core: quaternions are scalar first (:mod:`sim_core.quaternion`), the
rotor positions and spin directions are read from the mixer's matrix
(:func:`sim_core.mixer.mixing_matrix`), and the satellite group is drawn in lab-aligned axes with
the mapping's own ``lab_from_lvlh``.
"""
from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np

from sim_core import quaternion
from sim_core.mixer import mixing_matrix
from sim_core.satellite.specification import LEVEL_FROM_LVLH
from sim_core.vehicle import PRESETS

TRAIL_SEGMENTS = 600               # most segments drawn for the flown trail and the reference
REFERENCE_COLOR = (40, 110, 220)
TRAIL_COLOR = (240, 130, 20)
SATELLITE_TRACK_COLOR = (120, 60, 200)
MAPPED_BACK_COLOR = (240, 130, 20)
# A formation's members' trails (and their tracks mapped back), member 1 first: member 1 keeps a
# single run's orange, the others get colours of their own so each quadrotor can be told apart.
MEMBER_TRAIL_COLORS = (TRAIL_COLOR, (30, 170, 60), (0, 175, 200), (220, 60, 170), (150, 110, 40), (90, 90, 90),
                       (200, 200, 0), (120, 200, 120))
DEFAULT_ARM_LENGTH_M = 0.23
CAMERA_FOV_DEG = 50.0              # vertical field of view set on every client (viser's own is 75°)
FOLLOW_DISTANCE_ARMS = 10.0        # following, the camera sits this many arm lengths from the quadrotor


def rotor_layout() -> tuple[np.ndarray, np.ndarray]:
    """Rotor positions per arm length (4, 3) in the body frame and spin directions about body +z (4,).

    Read from the mixer (docs/DESIGN.md §6.2): the roll row ``l b y_i`` and the pitch row
    ``−l b x_i`` of ``U = M Ω²`` give each rotor's position, the yaw row's sign its spin (a rotor
    whose drag torque on the body is +z turns clockwise seen from above, −z).
    """
    vehicle = next(iter(PRESETS.values()))
    m = mixing_matrix(vehicle)
    lb = vehicle.arm_length_m * vehicle.thrust_coefficient
    positions = np.column_stack([-m[2] / lb, m[1] / lb, np.zeros(4)])
    spins = -np.sign(m[3])
    return positions, spins


ROTOR_LAYOUT, ROTOR_DIRECTIONS = rotor_layout()


def polyline_segments(points: np.ndarray, max_segments: int = TRAIL_SEGMENTS) -> np.ndarray:
    """(S, 2, 3) segments through at most ``max_segments + 1`` of ``points`` (first and last kept)."""
    points = np.asarray(points, dtype=np.float32)
    points = points[np.all(np.isfinite(points), axis=1)]
    if len(points) < 2:
        base = points[0] if len(points) else np.zeros(3, dtype=np.float32)
        return np.stack([base, base])[None]
    if len(points) > max_segments + 1:
        idx = np.unique(np.linspace(0, len(points) - 1, max_segments + 1).round().astype(int))
        points = points[idx]
    return np.stack([points[:-1], points[1:]], axis=1)


def box_edges(lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """(12, 2, 3) edges of the axis-aligned box between corners ``lo`` and ``hi``."""
    corners = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])
    edges = [(a, b) for a in range(8) for b in range(a + 1, 8) if bin(a ^ b).count("1") == 1]
    return np.array([[corners[a], corners[b]] for a, b in edges], dtype=np.float32)


def disc_mesh(radius: float, segments: int = 24) -> tuple[np.ndarray, np.ndarray]:
    """A flat disc in the xy plane (triangle fan), double-sided by the material."""
    angles = np.linspace(0.0, 2 * np.pi, segments, endpoint=False)
    rim = np.column_stack([radius * np.cos(angles), radius * np.sin(angles), np.zeros(segments)])
    vertices = np.vstack([[0.0, 0.0, 0.0], rim]).astype(np.float32)
    faces = np.array([[0, 1 + i, 1 + (i + 1) % segments] for i in range(segments)], dtype=np.uint32)
    return vertices, faces


@dataclasses.dataclass
class SatelliteTrack:
    """What the satellite group draws for one run (LVLH coordinates, orbit metres).

    Attributes
    ----------
    time_s : ndarray (K,)
        Orbit time of each sample (s), ``lab time / λ_T``.
    position_m : ndarray (K, 3)
        The satellite's own relative position in LVLH (x radial, y along-track, z cross-track).
    attitude_wxyz : ndarray (4,)
        The held attitude, body -> LVLH, scalar first.
    length_scale, time_scale : float
        λ_L (lab m per orbit m), λ_T (lab s per orbit s).
    lab_from_lvlh : ndarray (3, 3)
        ``lab vector = M @ LVLH vector``: the satellite group is drawn in lab-aligned axes.
    to_orbit : callable
        Lab positions (…, 3) -> LVLH positions (…, 3) (the mapping's inverse).
    """

    time_s: np.ndarray
    position_m: np.ndarray
    attitude_wxyz: np.ndarray
    length_scale: float
    time_scale: float
    lab_from_lvlh: np.ndarray
    to_orbit: Any

    def lab_to_lvlh(self, lab_m: np.ndarray) -> np.ndarray:
        """Map lab positions (…, 3) back to LVLH orbit metres."""
        return np.asarray(self.to_orbit(np.asarray(lab_m, dtype=float)))


def satellite_track(result: Any) -> SatelliteTrack | None:
    """The satellite group's data for a run, or None when the run is not a satellite emulation.

    ``result`` has ``scenario`` and ``time_s``. Uses the ``satellite`` reference's own similarity
    map (``reference.similarity()``): the satellite's track is its maneuver's kinematics at the
    orbit times of the run's rows, the quadrotor's track maps back with the map's inverse.
    """
    scenario = getattr(result, "scenario", None)
    reference = getattr(scenario, "reference", None)
    if getattr(reference, "type", None) != "satellite" or not hasattr(reference, "similarity"):
        return None
    sm = reference.similarity()
    sat = reference.satellite
    t_orbit = np.asarray(sm.time_to_orbit(np.asarray(result.time_s, dtype=float)))
    r, _, _ = sat.maneuver.kinematics(t_orbit, sat.mean_motion_rad_s, sat.maneuver_duration_s)
    attitude = quaternion.from_rotation_matrix(np.asarray(sat.rotation_body_to_lvlh(), dtype=float))
    return SatelliteTrack(time_s=t_orbit, position_m=np.asarray(r, dtype=float), attitude_wxyz=attitude,
                          length_scale=float(sm.length_scale), time_scale=float(sm.time_scale),
                          lab_from_lvlh=np.asarray(sm.lab_from_lvlh, dtype=float), to_orbit=sm.position_to_orbit)


def flight_volume(result: Any, positions: np.ndarray, reference: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
    """Lower and upper corners (m) of the flight volume to draw.

    The satellite emulation's lab volume (``reference.lab.volume_min_m`` / ``volume_max_m``) when
    the scenario has one; otherwise the box around the reference and the flown track, with a 0.5 m
    margin and the floor at z = 0 when the flight stays above it.
    """
    reference_model = getattr(getattr(result, "scenario", None), "reference", None)
    lab = getattr(reference_model, "lab", None)
    lo, hi = getattr(lab, "volume_min_m", None), getattr(lab, "volume_max_m", None)
    if lo is not None and hi is not None:
        return np.asarray(lo, dtype=float), np.asarray(hi, dtype=float)
    pts = [positions] + ([reference] if reference is not None else [])
    pts = np.concatenate([p[np.all(np.isfinite(p), axis=1)] for p in pts])
    if len(pts) == 0:
        pts = np.zeros((1, 3))
    lo, hi = pts.min(axis=0) - 0.5, pts.max(axis=0) + 0.5
    if pts[:, 2].min() >= 0:
        lo[2] = 0.0
    hi = np.maximum(hi, lo + 1.0)
    return lo, hi


def camera_pose(lo: np.ndarray, hi: np.ndarray, vehicle_m: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Camera position and look-at point that frame the flight volume and the vehicle.

    The camera looks at the middle of the box holding both from the lab's −y side, a little above
    and to the −x side, at a distance that fits that box in the ``CAMERA_FOV_DEG`` field of view
    (with 15 % margin; the scene sets that field of view on every client), so the quadrotor is a
    visible object, not a few pixels.
    """
    lo = np.asarray(lo, dtype=float)
    hi = np.asarray(hi, dtype=float)
    if vehicle_m is not None and np.all(np.isfinite(vehicle_m)):
        lo, hi = np.minimum(lo, vehicle_m), np.maximum(hi, vehicle_m)
    middle = (lo + hi) / 2
    radius = 0.5 * float(np.linalg.norm(hi - lo))
    distance = 1.15 * radius / np.tan(np.radians(CAMERA_FOV_DEG / 2))
    direction = np.array([-0.35, -0.85, 0.4])
    return middle + distance * direction / np.linalg.norm(direction), middle


class Scene:
    """The scene's objects (viser handles in ``handles``) and how a run and a frame are drawn.

    Parameters
    ----------
    server : viser.ViserServer
    handles : dict
        Filled with the scene's handles (shared with the GUI's, one dict for the view).
    """

    def __init__(self, server: Any, handles: dict[str, Any]) -> None:
        self.server = server
        self.h = handles
        self.camera: tuple[np.ndarray, np.ndarray] = camera_pose(np.array([-2.0, -2.0, 0.0]), np.array([2.0, 2.0, 3.0]))
        self.satellite_bounds: tuple[np.ndarray, np.ndarray] | None = None  # world box of the satellite group, when shown
        self.server.initial_camera.fov = float(np.radians(CAMERA_FOV_DEG))

    def build(self) -> None:
        """Add every object once; runs only move, resize and show or hide them."""
        scene = self.server.scene
        h = self.h
        h["grid"] = scene.add_grid("/lab/floor", width=4.0, height=4.0, cell_size=0.5, plane="xy")
        h["volume"] = scene.add_line_segments("/lab/volume", box_edges(np.array([-2.0, -2.0, 0.0]), np.array([2.0, 2.0, 3.0])),
                                              (120, 120, 120), thickness=1.5, thickness_units="screen")
        h["world_axes"] = scene.add_frame("/lab/world_axes", axes_length=0.4, axes_radius=0.01)
        h["reference"] = scene.add_line_segments("/lab/reference", polyline_segments(np.zeros((1, 3))),
                                                 REFERENCE_COLOR, thickness=2.5, thickness_units="screen")
        h["trail"] = scene.add_line_segments("/lab/trail", polyline_segments(np.zeros((1, 3))), TRAIL_COLOR,
                                             thickness=3.0, thickness_units="screen")
        self.build_quad(DEFAULT_ARM_LENGTH_M)
        # Satellite group: LVLH frame of the target, drawn beside the lab (placed per run).
        h["sat_root"] = scene.add_frame("/satellite", show_axes=False, position=(-6.0, 0.0, 1.5), visible=False)
        h["sat_lvlh"] = scene.add_frame("/satellite/lvlh", axes_length=0.6, axes_radius=0.015,
                                        wxyz=quaternion.from_rotation_matrix(LEVEL_FROM_LVLH))
        h["sat_target"] = scene.add_icosphere("/satellite/lvlh/target", radius=0.06, color=(60, 60, 60))
        h["sat_track"] = scene.add_line_segments("/satellite/lvlh/track", polyline_segments(np.zeros((1, 3))),
                                                 SATELLITE_TRACK_COLOR, thickness=2.5, thickness_units="screen")
        h["sat_mapped"] = scene.add_line_segments("/satellite/lvlh/mapped_back", polyline_segments(np.zeros((1, 3))),
                                                  MAPPED_BACK_COLOR, thickness=2.0, thickness_units="screen")
        h["sat_quad"] = scene.add_icosphere("/satellite/lvlh/quadrotor_mapped_back", radius=0.05, color=MAPPED_BACK_COLOR)
        h["sat_body"] = scene.add_frame("/satellite/lvlh/body", axes_length=0.3, axes_radius=0.012)
        h["sat_box"] = scene.add_box("/satellite/lvlh/body/bus", color=(200, 170, 60), dimensions=(0.2, 0.2, 0.3))
        for side in (-1, 1):
            scene.add_box(f"/satellite/lvlh/body/panel{'+' if side > 0 else '-'}", color=(40, 60, 140),
                          dimensions=(0.02, 0.45, 0.2), position=(0.0, side * 0.33, 0.0))
        h["sat_label"] = scene.add_label("/satellite/label", "satellite in LVLH around the target (× λ_L)",
                                         position=(0.0, 0.0, 1.2), anchor="bottom-center")
        h["lab_label"] = scene.add_label("/lab/label", "lab flight volume", position=(0.0, 0.0, 3.1),
                                         anchor="bottom-center")
        # A formation names each quadrotor (the first one's label; the others' are the members').
        h["quad_label"] = scene.add_label("/lab/quad_label", "member 1", position=(0.0, 0.0, 0.0),
                                          anchor="bottom-center", visible=False)

    def build_quad(self, arm: float) -> None:
        """The quadrotor ``/lab/quad``: body axes, two arms, a hub and four rotors (rotor 1 red)."""
        self.h["quad"], self.h["rotors"] = self.add_quad("/lab/quad", arm)
        self.h["arm_length"] = arm

    def add_quad(self, path: str, arm: float) -> tuple[Any, list[Any]]:
        """A quadrotor at scene path ``path``: body axes, two arms, a hub and four rotors (rotor 1 red).

        Parameters
        ----------
        path : str
            Scene path of its body frame (``/lab/quad`` for the first, ``/lab/member<i>/quad`` for
            a formation's other members).
        arm : float
            Arm length (m).

        Returns
        -------
        body, rotors
            The body frame's handle and the four rotor frames' handles.
        """
        scene = self.server.scene
        quad = scene.add_frame(path, axes_length=1.3 * arm, axes_radius=0.012 * arm / DEFAULT_ARM_LENGTH_M)
        thickness = 0.06 * arm
        scene.add_box(f"{path}/arm13", color=(70, 70, 70), dimensions=(2 * arm, thickness, 0.5 * thickness))
        scene.add_box(f"{path}/arm24", color=(70, 70, 70), dimensions=(thickness, 2 * arm, 0.5 * thickness))
        scene.add_box(f"{path}/hub", color=(30, 30, 30), dimensions=(0.35 * arm, 0.35 * arm, 0.15 * arm))
        vertices, faces = disc_mesh(0.45 * arm)
        rotor_colors = [(220, 60, 60), (230, 230, 230), (230, 230, 230), (230, 230, 230)]  # rotor 1 (front) red
        rotors = []
        for k in range(4):
            hub = ROTOR_LAYOUT[k] * arm + np.array([0.0, 0.0, 0.12 * arm])
            rotor = scene.add_frame(f"{path}/rotor{k + 1}", show_axes=False, position=hub)
            scene.add_mesh_simple(f"{path}/rotor{k + 1}/disc", vertices, faces, color=rotor_colors[k],
                                  opacity=0.35, side="double", cast_shadow=False)
            scene.add_box(f"{path}/rotor{k + 1}/blade", color=(20, 20, 20),
                          dimensions=(0.9 * arm, 0.08 * arm, 0.02 * arm))
            rotors.append(rotor)
        return quad, rotors

    def member_handles(self, k: int, arm: float) -> dict[str, Any]:
        """The drawn objects of formation member ``k + 2`` (the members after the first), made on
        first use and rebuilt for another arm length: ``quad``, ``rotors``, ``trail``,
        ``reference``, ``label`` in the lab and ``sat_body``, ``sat_track``, ``sat_mapped``,
        ``sat_quad`` in the LVLH frame."""
        scene = self.server.scene
        members = self.h.setdefault("members", [])
        while len(members) <= k:
            i = len(members) + 2
            colour = MEMBER_TRAIL_COLORS[(i - 1) % len(MEMBER_TRAIL_COLORS)]
            zero = polyline_segments(np.zeros((1, 3)))
            m = {
                "trail": scene.add_line_segments(f"/lab/member{i}/trail", zero, colour, thickness=3.0,
                                                 thickness_units="screen"),
                "reference": scene.add_line_segments(f"/lab/member{i}/reference", zero, REFERENCE_COLOR,
                                                     thickness=2.5, thickness_units="screen"),
                "sat_track": scene.add_line_segments(f"/satellite/lvlh/member{i}/track", zero, SATELLITE_TRACK_COLOR,
                                                     thickness=2.5, thickness_units="screen"),
                "sat_mapped": scene.add_line_segments(f"/satellite/lvlh/member{i}/mapped_back", zero, colour,
                                                      thickness=2.0, thickness_units="screen"),
                "sat_quad": scene.add_icosphere(f"/satellite/lvlh/member{i}/quadrotor_mapped_back", radius=0.05,
                                                color=colour),
                "sat_body": scene.add_frame(f"/satellite/lvlh/member{i}/body", axes_length=0.3, axes_radius=0.012),
                "label": scene.add_label(f"/lab/member{i}/label", f"member {i}", position=(0.0, 0.0, 0.0),
                                         anchor="bottom-center"),
                "arm_length": None,
            }
            scene.add_box(f"/satellite/lvlh/member{i}/body/bus", color=(200, 170, 60), dimensions=(0.2, 0.2, 0.3))
            for side in (-1, 1):
                scene.add_box(f"/satellite/lvlh/member{i}/body/panel{'+' if side > 0 else '-'}", color=(40, 60, 140),
                              dimensions=(0.02, 0.45, 0.2), position=(0.0, side * 0.33, 0.0))
            members.append(m)
        m = members[k]
        if m["arm_length"] is None or abs(m["arm_length"] - arm) > 1e-9:
            if m["arm_length"] is not None:
                m["quad"].remove()
            m["quad"], m["rotors"] = self.add_quad(f"/lab/member{k + 2}/quad", arm)
            m["arm_length"] = arm
        return m

    def show_members(self, tracks: list[Any]) -> None:
        """Show the objects of a formation's members after the first (``tracks``), hide the rest."""
        for k, member in enumerate(tracks):
            m = self.member_handles(k, member.arm_length_m)
            for name in ("quad", "trail", "label"):
                m[name].visible = True
            for name in ("sat_body", "sat_track", "sat_mapped", "sat_quad"):  # place_satellite shows them
                m[name].visible = False
            m["trail"].points = polyline_segments(member.position_m[:1])
            if member.reference_m is not None:
                m["reference"].points = polyline_segments(member.reference_m)
                m["reference"].visible = True
            else:
                m["reference"].visible = False
        for m in self.h.get("members", [])[len(tracks):]:
            for name in ("quad", "trail", "reference", "label", "sat_body", "sat_track", "sat_mapped", "sat_quad"):
                m[name].visible = False

    def draw_run(self, track: Any, show_satellite: bool) -> None:
        """Volume, floor, reference, frame size and the satellite group of a newly shown run."""
        h = self.h
        if track is None:
            return
        lo, hi = track.volume
        size = hi - lo
        h["volume"].points = box_edges(lo, hi)
        h["grid"].position = ((lo[0] + hi[0]) / 2, (lo[1] + hi[1]) / 2, lo[2])
        h["grid"].width, h["grid"].height = float(size[0]), float(size[1])
        h["lab_label"].position = ((lo[0] + hi[0]) / 2, (lo[1] + hi[1]) / 2, hi[2] + 0.1)
        self.satellite_bounds = None
        self.show_members((track.members or [])[1:])
        self.h["quad_label"].visible = bool(track.members)
        self.place_satellite(track, show_satellite, lo, hi)
        self.frame_camera(lo, hi, track.position_m[0] if len(track.position_m) else None)
        if abs(track.arm_length_m - h["arm_length"]) > 1e-9:
            h["quad"].remove()
            self.build_quad(track.arm_length_m)
        if track.reference_m is not None:
            h["reference"].points = polyline_segments(track.reference_m)
            h["reference"].visible = True
        else:
            h["reference"].visible = False

    def place_satellite(self, track: Any, show_satellite: bool, lo: np.ndarray, hi: np.ndarray) -> None:
        """Place the satellite group beside the lab (shown for emulation runs) and keep its world box.

        Parameters
        ----------
        track : Track
            The run shown; its ``satellite`` is None for a run that emulates none.
        show_satellite : bool
            Whether the panel shows the satellite group.
        lo, hi : numpy.ndarray
            The lab's flight volume corners (m).
        """
        h = self.h
        size = hi - lo
        sat = track.satellite
        visible = sat is not None and show_satellite
        h["sat_root"].visible = visible
        if not visible:
            return
        # Beside the lab on its −x side (the left of the default view, away from the control
        # panel on the right), at the height of the lab's centre, drawn at the lab's scale
        # (orbit metres × λ_L) in lab-aligned axes, so the two groups can be compared by eye.
        scale = sat.length_scale
        m = sat.lab_from_lvlh
        others = [(k, t) for k, t in enumerate((track.members or [])[1:]) if t.satellite is not None]
        world = np.vstack([sat.position_m * scale @ m.T, np.zeros((1, 3))]
                          + [t.satellite.position_m * scale @ m.T for _, t in others])
        box_lo, box_hi = world.min(axis=0), world.max(axis=0)
        half_length = 0.5 * (box_hi[0] - box_lo[0])
        centre = (lo + hi) / 2
        gap = 0.25 * float(size[0]) + 0.5
        target = np.array([lo[0] - gap - half_length, centre[1], centre[2]])
        origin = target - (box_lo + box_hi) / 2
        h["sat_root"].position = origin
        h["sat_track"].points = polyline_segments(sat.position_m * scale)
        h["sat_mapped"].points = polyline_segments(sat.lab_to_lvlh(track.position_m) * scale)
        h["sat_lvlh"].wxyz = quaternion.from_rotation_matrix(m)
        h["sat_body"].wxyz = sat.attitude_wxyz
        icon = 0.1 * float(np.max(size))
        h["sat_body"].scale = icon / 0.3
        for k, member in others:
            mh = self.member_handles(k, member.arm_length_m)
            for name in ("sat_body", "sat_track", "sat_mapped", "sat_quad"):
                mh[name].visible = True
            mh["sat_track"].points = polyline_segments(member.satellite.position_m * scale)
            mh["sat_mapped"].points = polyline_segments(member.satellite.lab_to_lvlh(member.position_m) * scale)
            mh["sat_body"].wxyz = member.satellite.attitude_wxyz
            mh["sat_body"].scale = icon / 0.3
        h["sat_label"].position = ((box_lo + box_hi) / 2 * np.array([1.0, 1.0, 0.0])) + np.array([0.0, 0.0, box_hi[2] + 0.3])
        margin = np.full(3, 0.5 * icon + 0.3)  # the body drawn on the track, and its label above
        self.satellite_bounds = (origin + box_lo - margin, origin + box_hi + margin)

    def frame_camera(self, lo: np.ndarray, hi: np.ndarray, vehicle_m: np.ndarray | None) -> None:
        """Frame the flight volume, the vehicle and (when shown) the satellite group: for clients that
        connect later and those here now."""
        if self.satellite_bounds is not None and self.h["sat_root"].visible:
            lo = np.minimum(lo, self.satellite_bounds[0])
            hi = np.maximum(hi, self.satellite_bounds[1])
        position, look_at = camera_pose(lo, hi, vehicle_m)
        self.camera = (position, look_at)
        self.server.initial_camera.position = position
        self.server.initial_camera.look_at = look_at
        for client in self.server.get_clients().values():
            self.aim(client, position, look_at)

    @staticmethod
    def aim(client: Any, position: np.ndarray, look_at: np.ndarray) -> None:
        """Point one client's camera (both in one message), with the field of view framing assumes."""
        fov = float(np.radians(CAMERA_FOV_DEG))
        try:
            current = client.camera.fov
        except AssertionError:  # the client has not reported its camera yet
            current = None
        with client.atomic():
            if current is None or abs(current - fov) > 1e-6:
                client.camera.fov = fov
            client.camera.position = position
            client.camera.look_at = look_at

    def follow_pose(self, vehicle_m: np.ndarray, offset: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
        """Camera close behind the quadrotor, looking at it.

        Parameters
        ----------
        vehicle_m : numpy.ndarray
            The quadrotor's position (m).
        offset : numpy.ndarray or None
            Camera position minus look-at point of the current view: its direction is kept (the
            framing's direction when None or zero).

        Returns
        -------
        position, look_at : numpy.ndarray
            ``FOLLOW_DISTANCE_ARMS`` arm lengths from the quadrotor along ``offset``, and the quadrotor.
        """
        direction = np.array([-0.35, -0.85, 0.4]) if offset is None or not np.linalg.norm(offset) > 0 else np.asarray(offset, float)
        direction = direction / np.linalg.norm(direction)
        distance = FOLLOW_DISTANCE_ARMS * float(self.h["arm_length"])
        return np.asarray(vehicle_m, float) + distance * direction, np.asarray(vehicle_m, float)

    def draw_satellite(self, track: Any, t: float, lab_position_m: np.ndarray,
                       handles: dict[str, Any] | None = None) -> None:
        """The satellite body on its LVLH track at run time ``t`` and the mapped-back quadrotor.

        Parameters
        ----------
        track : Track
            The run (or formation member) whose satellite is drawn.
        t : float
            Run time (s).
        lab_position_m : numpy.ndarray
            The quadrotor's lab position (m) at ``t``.
        handles : dict, optional
            The member's handles (:meth:`member_handles`); the first quadrotor's by default.
        """
        h = self.h if handles is None else handles
        sat = track.satellite
        i, f = track.index_at(t)
        j = min(i + 1, len(sat.position_m) - 1)
        lvlh = (1 - f) * sat.position_m[i] + f * sat.position_m[j]
        h["sat_body"].position = lvlh * sat.length_scale
        h["sat_quad"].position = sat.lab_to_lvlh(lab_position_m[None])[0] * sat.length_scale
