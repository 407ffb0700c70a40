"""Suction cup: a cup body on the tool flange and a LeafSystem that applies the vacuum force.

Drake has no suction model, so the gripper is a force element of our own. Its model (per evaluation):

1. Lip ring. ``N`` points ``p_i = X_WT [r cos(2 pi i/N), r sin(2 pi i/N), 0]`` on the lip circle of
   radius ``r`` in the tip frame T (origin at the lip centre, +z along the approach, out of the cup).
2. Target. The nearest non-robot geometry to the lip centre, found with
   ``QueryObject.ComputeSignedDistanceToPoint`` (threshold ``max_gap``), names the target body.
3. Gaps. ``d_i`` = signed distance from ``p_i`` to the target body's geometries, searched up to
   ``max_gap + lip_stroke`` (``inf`` beyond: an edge overhang), ``d_c`` the same at the lip centre.
4. Compliant lip. A bellows cup is not rigid: its lip tilts to meet a surface up to a few degrees
   off its axis (``bellows_tilt_deg``, 15 deg for a 1.5-fold bellows) and its near side is pushed in
   by the compression stroke (``lip_stroke``) while the far side still reaches down. The lip
   distances are therefore measured against the best plane through them (least squares,
   ``d_i ~ a + b x_i + c y_i`` in T, ``hypot(b, c)`` = sine of the surface's tilt to the lip): the
   lip conforms to that plane's tilt up to ``conform_tilt_deg`` (the smaller of the bellows tilt and
   the tilt the stroke allows across the lip, ``asin(stroke / 2r)``), and only the part beyond it,
   plus the surface's deviation from a plane (a step, a crease, a strong curvature), is left open:
   ``u_i = d_i - k (b x_i + c y_i)`` with ``k = min(1, sin(conform) / hypot(b, c))``. The gaps are
   ``g_i = u_i - min(min_j u_j, d_c) + max(min(min_j d_j, d_c), 0)``: the opening left after the lip
   has conformed, plus the distance still to go before the lip touches at all (so the seal rises
   smoothly as the cup closes in, and a bump under the lip centre holds the lip open).
   Contact is compliant, so a pressed cup sinks into its target a little; the gaps do not depend
   on that depth, so the seal depends on the surface's shape and not on how hard the cup presses.
5. Closure per point: ``c_i = clip((max_gap - g_i) / (max_gap - seal_tolerance), 0, 1)``: the lip
   closes gaps up to ``seal_tolerance`` completely and not at all beyond ``max_gap``.
6. Seal quality ``q = min_i c_i``: the vacuum leaks through the widest opening, so one open spot on
   the ring (a step, a crease, an edge) spoils the whole seal.
7. Hold force ``F = P * pi r^2 * q``: the pressure difference over the sealed area, reduced by the
   leak (``q`` < 1: air flows in through the widest gap and the pressure under the cup drops). It
   does not depend on the target's mass: a 0.6 g film and a 2 kg tin are held by the same 42 N
   (at r = 15 mm, 60 kPa) and a body heavier than that, or one peeled off by tilt or inertia until
   its lip gap opens, is lost.
8. Two regimes. The force is explicit (computed from the state at the start of a plant step):
   * Seated (the lip is on the target: its nearest lip or centre distance is within
     ``seal_tolerance``, the gap the compliant lip closes): a grip. The
     vacuum supplies the wrench that keeps the target moving with the cup (removing ``grip_gain`` of
     their relative motion per plant step and carrying the target's weight), up to its capacity in
     the tip frame: a pull (never a push) of ``F``, a shear of ``friction * F``, a peel moment of ``F r``, a twist
     of ``friction * F r`` (``SuctionSystem._grip``). The capacity is the physical limit, the same
     for a film and a tin; the required wrench is what the target's inertia demands, so it needs no
     stability bound (a fixed ``F`` pressed onto a 1 g film would instead push it through the
     compliant lip contact in one step). Needs the ``body_velocities`` input; without it, or for a
     target without inertia (the world), the drawing pull below holds it.
   * Drawing (not yet touching): the pull, ``F`` shared by the application points (the lip
     centre's and every lip point's nearest target point, each pulled along its outward normal
     toward the lip), brings the surface to the lip. As a function of the gap
     it acts like a spring of stiffness ``F / seat_depth``; an explicit spring on a light body is
     only stable for ``k h^2 / m`` well below 1, so while drawing the stiffness is bounded by
     ``draw_stiffness * m / h^2`` and the pull by the draw speed: a real generator evacuates the cup
     at a finite volume flow Q, so an unsealed surface approaches the lip at most at about ``Q / A``
     (``draw_speed``; with the optional ``body_velocities`` input connected, the pull is limited to
     ``m (draw_speed - v) / h``). These bound how fast the surface arrives, not how hard it is held.

A flat face seals at any tilt up to ``conform_tilt_deg``; beyond it the excess tilt opens
``2 r (sin(tilt) - sin(conform))`` across the lip. A sphere of radius R leaves about
``R - sqrt(R^2 - r^2)`` at the lip, a cylinder side that much across its axis, a step its height,
so strongly curved, small, creased or edge-straddling targets fail like on a real gripper, and
heavy ones slip out once their weight (plus their inertia in the transfer) exceeds ``F``.

Cost: when the vacuum is off the force output is an empty list (no query). When on, it costs
``N + 1`` point queries per plant step (a few microseconds each) plus Python overhead; one cached
evaluation per step serves all output ports.
"""

from __future__ import annotations

import dataclasses
import functools
import math

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.geometry import AddContactMaterial, Cylinder, ProximityProperties, QueryObject, Sphere
from pydrake.math import RigidTransform
from pydrake.multibody.math import SpatialForce, SpatialVelocity
from pydrake.multibody.plant import CoulombFriction, ExternallyAppliedSpatialForce
from pydrake.multibody.tree import SpatialInertia
from pydrake.systems.framework import BasicVector, LeafSystem, ValueProducer

from wastegan.grasp.params import DEFAULT_CUP_RADIUS_M

NO_BODY = -1.0  # attached_body output when nothing is held
_MEMO_TOLERANCE = 1e-4  # (m) lip motion on the target below which the lip queries are reused


@dataclasses.dataclass
class SuctionParams:
    """Suction-cup geometry and vacuum model (SI units)."""

    radius: float = DEFAULT_CUP_RADIUS_M  # lip radius r (m): the cell's cup, which GraspParams read
    pressure: float = 60_000.0  # vacuum pressure difference P (Pa); F_max = P pi r^2 = 42 N at r = 15 mm
    max_gap: float = 0.006  # lip gap (m) at which a lip point no longer closes at all
    seal_tolerance: float = 0.003  # lip gap (m) the compliant lip closes completely
    # bellows compliance (module docstring, item 4): a 1.5-fold bellows cup of 30 mm conforms to a
    # surface tilted by up to about 15 deg and compresses by a few mm along its axis
    bellows_tilt_deg: float = 15.0  # largest surface tilt (to the cup axis) the lip conforms to
    lip_stroke: float = 0.008  # compression stroke of the bellows (m): how far the near side of the lip gives
    lip_points: int = 12  # N sample points on the lip ring
    cup_length: float = 0.02  # cup (bellows) length along the tool axis (m)
    rod_length: float = 0.10  # extension rod between flange and cup (m): keeps the wrist off the clutter
    rod_radius: float = 0.012
    mass: float = 0.25  # rod + cup (kg)
    friction: float = 0.9  # rubber lip on dry surfaces
    contact_stiffness: float = 1.0e5  # point-contact stiffness of the lip (N/m)
    contact_dissipation: float = 10.0  # Hunt-Crossley dissipation (s/m; TAMSI/similar/lagged solvers)
    contact_relaxation_time: float = 0.01  # SAP dissipation time scale (s); Drake's 0.1 s default creeps
    seal_threshold: float = 0.5  # q above which the cup counts as sealed (planner's contact test)
    lip_contacts: int = 8  # contact spheres on the lip ring: a held object rests on the whole ring
    lip_contact_radius: float = 0.002  # (m); they protrude this far beyond the cup face
    seat_depth: float = 0.001  # the pull fades to 0 as the surface is pressed this far past the lip plane (m)
    blow_off_fraction: float = 0.1  # release pulse pushes the target off with this fraction of P A
    # explicit-force stability bound: the pull's stiffness on a body of mass m is at most this times
    # m / h^2 (h = plant time step) while the surface is drawn in; see the module docstring, item 8
    draw_stiffness: float = 0.25
    # the surface is drawn onto the lip no faster than this (m/s): the vacuum generator's volume flow
    # over the cup area (about 20 L/min through a 30 mm cup gives ~0.5 m/s); needs the body_velocities input
    draw_speed: float = 0.3
    # seated hold: the share of the target's motion relative to the cup the grip removes per plant step
    # (an explicit damper of gain m / h is at its stability limit; half of it settles in a few steps)
    grip_gain: float = 0.5
    grip_integral: float = 0.2  # share of the grip's last correction added to its learned load per step

    def __post_init__(self):
        for name in ("radius", "pressure", "max_gap", "cup_length", "rod_length", "rod_radius", "mass"):
            if not getattr(self, name) > 0:
                raise ValueError(f"suction.{name} must be > 0, got {getattr(self, name)!r}")
        if not 0 <= self.seal_tolerance < self.max_gap:
            raise ValueError(f"suction.seal_tolerance must lie in [0, max_gap={self.max_gap}), "
                             f"got {self.seal_tolerance!r}")
        if not 0 <= self.bellows_tilt_deg < 60:
            raise ValueError(f"suction.bellows_tilt_deg must lie in [0, 60), got {self.bellows_tilt_deg!r}")
        if not 0 <= self.lip_stroke < 2 * self.radius:
            raise ValueError(f"suction.lip_stroke must lie in [0, 2 * radius = {2 * self.radius:g}), "
                             f"got {self.lip_stroke!r}")
        if not self.seat_depth > 0:
            raise ValueError(f"suction.seat_depth must be > 0, got {self.seat_depth!r}")
        if not 0 < self.lip_contact_radius < min(self.radius, self.cup_length) / 2:
            raise ValueError(f"suction.lip_contact_radius must lie in (0, min(radius, cup_length) / 2), "
                             f"got {self.lip_contact_radius!r}")
        if not self.draw_speed > 0:
            raise ValueError(f"suction.draw_speed must be > 0, got {self.draw_speed!r}")
        if not 0 <= self.grip_integral < 1:
            raise ValueError(f"suction.grip_integral must lie in [0, 1), got {self.grip_integral!r}")
        if not 0 < self.grip_gain < 1:
            raise ValueError(f"suction.grip_gain must lie in (0, 1), got {self.grip_gain!r}")
        if not 0 < self.draw_stiffness <= 1:
            raise ValueError(f"suction.draw_stiffness must lie in (0, 1], got {self.draw_stiffness!r}")
        if int(self.lip_points) < 3:
            raise ValueError(f"suction.lip_points must be >= 3, got {self.lip_points!r}")
        if not 0 < self.seal_threshold <= 1:
            raise ValueError(f"suction.seal_threshold must lie in (0, 1], got {self.seal_threshold!r}")

    @property
    def area(self) -> float:
        return math.pi * self.radius**2

    @property
    def max_force(self) -> float:
        return self.pressure * self.area

    @property
    def conform_tilt_deg(self) -> float:
        """The surface tilt the lip conforms to: the bellows' tilt, or less where the stroke cannot
        take up the lip's rise across its diameter (``2 r sin(tilt) <= lip_stroke``)."""
        return min(self.bellows_tilt_deg, math.degrees(math.asin(self.lip_stroke / (2 * self.radius))))

    def opening_at_tilt(self, tilt_deg: float) -> float:
        """Lip gap (m) a flat face tilted by ``tilt_deg`` to the cup axis leaves after the lip conforms."""
        excess = math.sin(math.radians(abs(tilt_deg))) - math.sin(math.radians(self.conform_tilt_deg))
        return 2 * self.radius * max(excess, 0.0)

    @property
    def lip_reach(self) -> float:
        """How far (m) from a lip point a surface still counts for the seal: ``max_gap`` beyond a fully
        conformed, compressed lip."""
        return self.max_gap + self.lip_stroke

    @property
    def length(self) -> float:
        """Flange-to-lip distance (m)."""
        return self.rod_length + self.cup_length


@dataclasses.dataclass
class SuctionCup:
    """Handles of the cup added to a plant: its body and the tip frame T (lip centre, +z = approach)."""

    body: object
    tip_frame: object
    X_FT: RigidTransform  # tip pose in the flange frame it is welded to
    params: SuctionParams


def add_suction_cup(plant, flange_frame, params: SuctionParams | None = None, name: str = "suction_cup",
                    color=(0.15, 0.15, 0.15, 1.0)) -> SuctionCup:
    """Weld a rod + cup body to ``flange_frame`` (its +z pointing out of the flange) with collision
    cylinders for both (when the plant has a SceneGraph), and a tip frame at the lip centre."""
    params = params or SuctionParams()
    model = flange_frame.model_instance()
    inertia = SpatialInertia.SolidCylinderWithMassAboutEnd(params.mass, params.radius, params.length,
                                                            [0.0, 0.0, 1.0])
    body = plant.AddRigidBody(name, model, inertia)
    plant.WeldFrames(flange_frame, body.body_frame(), RigidTransform())
    if plant.geometry_source_is_registered():  # a control model without a SceneGraph needs the mass only
        contact = ProximityProperties()
        AddContactMaterial(dissipation=params.contact_dissipation, point_stiffness=params.contact_stiffness,
                           friction=CoulombFriction(params.friction, params.friction), properties=contact)
        contact.AddProperty("material", "relaxation_time", params.contact_relaxation_time)
        rod = Cylinder(params.rod_radius, params.rod_length)
        cup = Cylinder(params.radius, params.cup_length)
        X_rod = RigidTransform([0.0, 0.0, params.rod_length / 2])
        X_cup = RigidTransform([0.0, 0.0, params.rod_length + params.cup_length / 2])
        rho = params.lip_contact_radius
        X_face = RigidTransform([0.0, 0.0, params.rod_length + (params.cup_length - rho) / 2])
        plant.RegisterCollisionGeometry(body, X_rod, rod, f"{name}_rod", contact)
        # The cup face sits one sphere radius behind the lip plane; a ring of small spheres forms the
        # lip, so an object pulled against the cup touches it at several points around the ring
        # (point contact with one flat face would give a single contact and let the object pivot).
        plant.RegisterCollisionGeometry(body, X_face, Cylinder(params.radius, params.cup_length - rho),
                                        f"{name}_cup", contact)
        for k in range(int(params.lip_contacts)):
            angle = 2 * math.pi * k / int(params.lip_contacts)
            X_k = RigidTransform([(params.radius - rho) * math.cos(angle), (params.radius - rho) * math.sin(angle),
                                  params.length - rho])
            plant.RegisterCollisionGeometry(body, X_k, Sphere(rho), f"{name}_lip_{k}", contact)
        plant.RegisterVisualGeometry(body, X_rod, rod, f"{name}_rod", np.array([0.7, 0.7, 0.72, 1.0]))
        plant.RegisterVisualGeometry(body, X_cup, cup, f"{name}_cup", np.array(color))
    X_FT = RigidTransform([0.0, 0.0, params.length])
    tip = plant.AddFrame(_fixed_frame(f"{name}_tip", body.body_frame(), X_FT))
    return SuctionCup(body=body, tip_frame=tip, X_FT=X_FT, params=params)


def _fixed_frame(name, parent, X):
    from pydrake.multibody.tree import FixedOffsetFrame

    return FixedOffsetFrame(name, parent, X)


@dataclasses.dataclass
class SuctionReading:
    """What one evaluation of the model found (also the content of the output ports)."""

    seal_quality: float = 0.0
    target_body: int = -1  # BodyIndex of the nearest non-robot body, -1 if none within max_gap
    center_gap: float = math.inf  # lip-centre distance to the target surface (m), from its deepest point
    contact_distance: float = math.inf  # smallest lip-ring or centre distance to the target (m; < 0 pressed)
    force: float = 0.0  # holding force of the vacuum, P A q (N); 0 when the vacuum is off
    tilt_deg: float = math.nan  # tilt of the plane through the lip distances to the lip (deg)


@dataclasses.dataclass
class SuctionMemory:
    """What the suction model carries from one plant step to the next, kept per Context (a cache entry
    with no prerequisites that each Context allocates for itself), never on the System: the last lip
    contact while the lip stays on its target (``_lip_contact``) and the grip's learned bias (``_grip``)."""

    contact: _LipContact | None = None
    grip: tuple | None = None  # (target body, time, bias force, bias moment, last corrections)


@dataclasses.dataclass(frozen=True)
class _LipContact:
    """The lip's geometry on its target, in the target body's frame B (rigid: constant while it is held)."""

    target: int  # body index
    target_frame: object  # its SceneGraph frame id (None for the world)
    X_BT: np.ndarray  # (3, 4) lip (tip) pose in B when measured
    quality: float  # seal quality q
    center_gap: float
    deepest: float  # most-pressed distance of the lip ring and centre (m, negative when pressed in)
    tilt: float  # deg, nan over an overhang
    points_B: np.ndarray  # (K, 3) the pull's application points: the centre's nearest point, then the lip's
    normals_B: np.ndarray  # (K, 3) their outward normals
    depths: np.ndarray  # (K,) their signed distances


class SuctionSystem(LeafSystem):
    """Vacuum force element of a suction cup (model in the module docstring).

    Inputs:  ``command`` (1: > 0.5 vacuum on, < -0.5 blow-off pulse, else off), ``query`` (SceneGraph
             query object).
    Outputs: ``spatial_forces`` (list[ExternallyAppliedSpatialForce], into the plant's applied
    spatial force input), ``seal_quality`` (1), ``attached_body`` (1: BodyIndex held by the vacuum, or
    -1), ``center_gap`` (1: lip-centre gap to the nearest surface, m; ``max_gap`` when none is near),
    ``contact_distance`` (1: smallest distance of the lip ring or centre to the target, m, negative
    when pressed in; ``max_gap`` when none is near: "the lip touches" even where the centre does not,
    e.g. over a dip).
    """

    def __init__(self, plant, cup: SuctionCup, robot_models=()):
        super().__init__()
        self._params = p = cup.params
        self._cup_body_index = int(cup.body.index())
        self._cup_frame_id = plant.GetBodyFrameIdOrThrow(cup.body.index())
        self._X_CT = cup.X_FT  # tip in cup body frame (the cup body frame is the flange frame)
        excluded = {int(m) for m in robot_models} | {int(cup.body.model_instance())}
        # geometry id -> (body index, body frame id); robot geometries are not suction targets.
        self._geometry_body: dict = {}
        self._geometry_body_frame: dict[int, object] = {}
        self._body_geometries: dict[int, frozenset] = {}
        world = plant.world_body()
        for i in range(plant.num_bodies()):
            body = plant.get_body(_body_index(i))
            if int(body.model_instance()) in excluded and body.index() != world.index():
                continue
            frame_id = plant.GetBodyFrameIdIfExists(body.index())
            geometries = plant.GetCollisionGeometriesForBody(body)
            for gid in geometries:
                self._geometry_body[gid] = (i, frame_id)
            self._geometry_body_frame[i] = frame_id
            self._body_geometries[i] = frozenset(geometries)
        self._world_index = int(world.index())
        # explicit-force stiffness bound per target body (module docstring, item 7)
        h = float(plant.time_step())
        self._max_stiffness = {}
        for i in self._body_geometries:
            mass = plant.get_body(_body_index(i)).default_mass() if i != self._world_index else math.inf
            self._max_stiffness[i] = p.draw_stiffness * mass / h**2 if h > 0 and np.isfinite(mass) else math.inf
        angles = 2 * np.pi * np.arange(int(p.lip_points)) / int(p.lip_points)
        self._lip_T = np.stack([p.radius * np.cos(angles), p.radius * np.sin(angles),
                                np.zeros_like(angles)], axis=1)  # (N, 3) in T
        # least-squares plane d = a + b x + c y through the lip distances: its pseudo-inverse, once
        self._plane_pinv = np.linalg.pinv(np.column_stack([np.ones(len(angles)), self._lip_T[:, :2]]))
        self._conform_sine = math.sin(math.radians(p.conform_tilt_deg))
        self._command = self.DeclareVectorInputPort("command", 1)
        self._query = self.DeclareAbstractInputPort("query", AbstractValue.Make(QueryObject()))
        # optional: plant.get_body_spatial_velocities_output_port() (module docstring, item 8)
        self._velocities = self.DeclareAbstractInputPort("body_velocities", AbstractValue.Make([SpatialVelocity()]))
        self._time_step = h
        self._mass = {i: plant.get_body(_body_index(i)).default_mass() for i in self._body_geometries
                      if i != self._world_index}
        # centre of mass (in B) and rotational inertia about it (in B) of every target: the grip's
        # required wrench (module docstring, item 8)
        self._inertia = {}
        for i in self._mass:
            M = plant.get_body(_body_index(i)).default_spatial_inertia()
            if np.isfinite(M.get_mass()) and M.get_mass() > 0:
                com = M.get_com()
                self._inertia[i] = (np.asarray(com), M.Shift(com).CalcRotationalInertia().CopyToFullMatrix3())
        self._gravity_W = np.asarray(plant.gravity_field().gravity_vector(), float)
        # the model's memory from step to step, one per Context (SuctionMemory)
        self._memory = self.DeclareCacheEntry("memory", ValueProducer(
            allocate=lambda: AbstractValue.Make(SuctionMemory()), calc=lambda c, v: None), {self.nothing_ticket()})
        # One geometric evaluation per context change (= per plant step), shared by all outputs; the
        # forces entry looks at the geometry only while the vacuum is on.
        self._geometry = self.DeclareCacheEntry("lip geometry", ValueProducer(
            allocate=lambda: AbstractValue.Make((SuctionReading(), None)),
            calc=lambda c, v: v.set_value(self.evaluate(c, with_force_terms=True))), {self._query.ticket()})
        self._applied = self.DeclareCacheEntry("vacuum forces", ValueProducer(
            allocate=lambda: AbstractValue.Make(([], SuctionReading())),
            calc=lambda c, v: v.set_value(self._forces(c))),
            {self._geometry.ticket(), self._command.ticket(), self._velocities.ticket()})
        self.DeclareAbstractOutputPort(
            "spatial_forces", lambda: AbstractValue.Make([ExternallyAppliedSpatialForce()]), self._calc_forces,
            {self._applied.ticket()})
        self.DeclareVectorOutputPort("seal_quality", 1, self._calc_quality, {self._geometry.ticket()})
        self.DeclareVectorOutputPort("attached_body", 1, self._calc_attached, {self._applied.ticket()})
        self.DeclareVectorOutputPort("center_gap", 1, self._calc_gap, {self._geometry.ticket()})
        self.DeclareVectorOutputPort("contact_distance", 1, self._calc_contact, {self._geometry.ticket()})

    @property
    def params(self) -> SuctionParams:
        return self._params

    def memory(self, context) -> SuctionMemory:
        """This Context's step-to-step memory of the model (``SuctionMemory``)."""
        return self._memory.Eval(context)

    def get_command_input_port(self):
        return self._command

    def get_query_input_port(self):
        return self._query

    def get_body_velocities_input_port(self):
        return self._velocities

    def vacuum_on(self, context) -> bool:
        return bool(self._command.Eval(context)[0] > 0.5)

    def blowing_off(self, context) -> bool:
        return bool(self._command.Eval(context)[0] < -0.5)

    # -- the model -------------------------------------------------------------------------------
    def _nearest_target(self, query, p_W):
        """(distance, body index, frame id, result) of the nearest non-robot geometry to p_W."""
        best = None
        for r in query.ComputeSignedDistanceToPoint(p_W, self._params.max_gap):
            owner = self._geometry_body.get(r.id_G)
            if owner is not None and (best is None or r.distance < best[0]):
                best = (r.distance, owner[0], owner[1], r)
        return best

    def evaluate(self, context, with_force_terms: bool = False):
        """One evaluation of the model -> SuctionReading (and the force application terms)."""
        p = self._params
        query = self._query.Eval(context)
        X_WC = query.GetPoseInWorld(self._cup_frame_id)
        X_WT = X_WC @ self._X_CT
        contact, X_WB = self._lip_contact(self.memory(context), query, X_WT)
        if contact is None:
            empty = SuctionReading(center_gap=p.max_gap, contact_distance=p.max_gap)
            return (empty, None) if with_force_terms else empty
        reading = SuctionReading(seal_quality=contact.quality, target_body=contact.target,
                                 center_gap=contact.center_gap, contact_distance=contact.deepest,
                                 tilt_deg=contact.tilt)
        if not with_force_terms:
            return reading
        # the pull's application points (the lip centre's and each lip point's nearest target point) and
        # their outward normals, from the target's frame into W
        R_WB = X_WB.rotation().matrix()
        points = contact.points_B @ R_WB.T + X_WB.translation()  # (K, 3)
        normals = contact.normals_B @ R_WB.T
        pull = (points, normals, contact.depths)
        # the poses go with the terms: the force and draw-limit code runs at every plant step and would
        # otherwise ask the query for them again
        return reading, (X_WT, contact.target_frame, points[0], normals[0], contact.deepest, pull, X_WB, X_WC)

    def _lip_contact(self, memory: SuctionMemory, query, X_WT) -> tuple[_LipContact | None, RigidTransform | None]:
        """The lip's geometry on its target (None when no target is within ``max_gap``) and the target's pose.

        Everything in it depends only on the lip's pose relative to the (rigid) target, so it is memoized
        on that pose while the lip touches its target: while the cup carries an object, which moves with
        it, the N + 1 point queries of a step are replaced by a pose comparison (a new query once the lip
        has moved more than ``_MEMO_TOLERANCE`` on the target). The nearest-target search is skipped only
        then, since with the lip on the target nothing else can come between them."""
        memo = memory.contact
        if memo is not None:
            X_WB = query.GetPoseInWorld(memo.target_frame) if memo.target_frame is not None else RigidTransform()
            moved = np.abs(X_WB.InvertAndCompose(X_WT).GetAsMatrix34() - memo.X_BT).max(axis=0)
            if moved[:3].max() * self._params.radius + moved[3] <= _MEMO_TOLERANCE:
                return memo, X_WB
        p_WTo = X_WT.translation()
        center = self._nearest_target(query, p_WTo)
        if center is None:
            memory.contact = None
            return None, None
        center_distance, target, target_frame, center_result = center
        X_WB = query.GetPoseInWorld(target_frame) if target_frame is not None else RigidTransform()
        distances, p_WN, n_W = self._lip_distances(query, self._body_geometries[target], X_WT)
        gaps, tilt = self._lip_gaps(distances, center_distance)
        p = self._params
        deepest = min(center_distance, float(distances.min()))  # most-pressed point of lip and centre
        closure = np.clip((p.max_gap - gaps) / (p.max_gap - p.seal_tolerance), 0.0, 1.0)
        # nearest target point of the centre: the query point less its signed distance along the gradient
        # (Q = N + d grad)
        grad_W = np.asarray(center_result.grad_W)
        found = np.isfinite(distances)
        points_W = np.vstack([(p_WTo - center_distance * grad_W)[None], p_WN[found]])
        R_WB = X_WB.rotation().matrix()  # into B: R_BW = R_WB^T
        contact = _LipContact(
            target=target, target_frame=target_frame, X_BT=X_WB.InvertAndCompose(X_WT).GetAsMatrix34(),
            quality=float(closure.min()), center_gap=center_distance - min(deepest, 0.0), deepest=deepest,
            tilt=tilt, points_B=(points_W - X_WB.translation()) @ R_WB,
            normals_B=np.vstack([grad_W[None], n_W[found]]) @ R_WB,
            depths=np.concatenate([[center_distance], distances[found]]))
        memory.contact = contact if deepest <= p.seal_tolerance else None
        return contact, X_WB

    def _lip_gaps(self, distances: np.ndarray, center_distance: float) -> tuple[np.ndarray, float]:
        """Lip gaps after the bellows conforms (module docstring, item 4) and the tilt of the plane
        through the lip distances (deg; nan where a lip point finds no surface: an overhang, whose
        gap stays inf)."""
        if not np.all(np.isfinite(distances)):
            offset = min(center_distance, float(distances.min()), 0.0)
            return distances - offset, math.nan
        a, b, c = self._plane_pinv @ distances
        slope = math.hypot(b, c)  # sine of the surface's tilt to the lip plane
        keep = 1.0 if slope <= self._conform_sine else self._conform_sine / slope  # the tilt the lip takes up
        conformed = distances - keep * (b * self._lip_T[:, 0] + c * self._lip_T[:, 1])
        touch = max(min(float(distances.min()), center_distance), 0.0)  # still to go before the lip touches
        gaps = conformed - min(float(conformed.min()), center_distance) + touch
        return gaps, math.degrees(math.asin(min(slope, 1.0)))

    def _lip_distances(self, query, target_geoms, X_WT) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Signed distances of the lip points to the target body's geometries (``inf`` beyond
        ``lip_reach``), with the nearest target points and outward normals in W: (N,), (N, 3), (N, 3)."""
        n = len(self._lip_T)
        distances, p_WN, n_W = np.full(n, np.inf), np.zeros((n, 3)), np.zeros((n, 3))
        reach = self._params.lip_reach
        for i, p_W in enumerate(X_WT.multiply(self._lip_T.T).T):  # (N, 3) lip points in W
            for r in query.ComputeSignedDistanceToPoint(p_W, reach):
                if r.id_G in target_geoms and r.distance < distances[i]:
                    distances[i] = r.distance
                    n_W[i] = r.grad_W
                    p_WN[i] = p_W - r.distance * n_W[i]  # the nearest point (Q = N + d grad)
        return distances, p_WN, n_W

    def _forces(self, context) -> tuple[list, SuctionReading]:
        command = float(self._command.Eval(context)[0])  # read once: this runs at every plant step
        blow = command < -0.5
        if not (blow or command > 0.5):
            return [], SuctionReading()
        reading, terms = self._geometry.Eval(context)
        reading = dataclasses.replace(reading)  # the cached geometry stays as it is
        if blow:
            return self._blow_off(context, reading, terms), SuctionReading(center_gap=reading.center_gap,
                                                                           contact_distance=reading.contact_distance)
        if terms is None or reading.seal_quality <= 0.0:
            return [], reading
        X_WT, target_frame, p_WN, grad_W, deepest, pull, X_WB, X_WC = terms
        # The pressure acts over the whole sealed area, so the pull is shared by K application points,
        # the nearest target points of the lip centre and of every lip point, each pulled along its
        # outward surface normal (toward the lip): where the surface starts to peel off one side of
        # the lip, that side keeps its pull while the other side's contact pushes back, which holds a
        # target against tilting (a single central pull would let it pivot about one lip contact).
        # Along a cylinder's or sphere's normals the pull passes through its axis, so suction centres
        # a curved target under the cup instead of rolling it away.
        p = self._params
        reading.force = p.max_force * reading.seal_quality  # the vacuum's hold force, P A q
        points, normals, depths = pull
        share = 1.0 / len(points)
        if deepest <= p.seal_tolerance:  # the compliant lip is on the surface (item 5: gaps it closes)
            grip = self._grip(context, reading, X_WT, X_WB, X_WC)
            if grip is not None:  # seated (module docstring, item 8)
                f_W, tau_W, p_W = grip
                return self._force_pair(context, reading.target_body, target_frame, p_W, f_W, tau_W, X_WB,
                                        X_WC), reading
        # Drawing (or no grip): a spring over seat_depth, bounded for stability on light bodies and by the draw
        # speed, brings the surface onto the lip without shooting it through.
        stiffness = min(reading.force / p.seat_depth, self._max_stiffness.get(reading.target_body, math.inf))
        magnitudes = np.minimum(reading.force * share, stiffness * share * np.maximum(depths + p.seat_depth, 0.0))
        total = float(magnitudes.sum())
        if total <= 0.0:
            return [], reading
        limit = self._draw_limit(context, reading.target_body, X_WT, p_WN, grad_W, X_WB, X_WC)
        magnitudes = magnitudes * min(1.0, limit / total)
        forces_W = magnitudes[:, None] * normals  # (K, 3) on the target
        torque_W = np.cross(points - p_WN, forces_W).sum(axis=0)  # about p_WN
        return self._force_pair(context, reading.target_body, target_frame, p_WN, forces_W.sum(axis=0),
                                torque_W, X_WB, X_WC), reading

    def _grip(self, context, reading: SuctionReading, X_WT, X_WB, X_WC):
        """Seated hold (module docstring, item 8): the wrench that keeps the target moving with the cup,
        within the vacuum's capacity. Returns (force, moment about the point, point) in W, or None where
        it does not apply (the world, a body without inertia, or the velocities input not connected).

        The required wrench at the target's centre of mass is what removes its motion relative to the
        cup within a few steps (gain ``grip_gain`` per step, an explicit damper below its stability
        limit) and carries its weight. The vacuum supplies it up to its capacity, in the tip frame:
        a pull along the axis of at most ``F = P A q``; a shear of at most ``friction * F`` (the lip is
        pressed on by F); a peel moment of at most ``F r`` (tipping the sealed disk about its rim
        lifts the pressure's resultant through r); a twist of at most ``friction * F r``. A component
        beyond its capacity is clipped, so a heavier body sinks away from the lip, a fast transfer
        shears or peels its load off, and the opened gap then spoils the seal."""
        if (reading.target_body not in self._inertia or not self._time_step > 0
                or not self._velocities.HasValue(context)):
            return None
        p = self._params
        com_B, inertia_B = self._inertia[reading.target_body]
        R_WB = X_WB.rotation().matrix()
        p_Wcm = X_WB.translation() + R_WB @ com_B
        velocities = self._velocities.Eval(context)
        V_B = velocities[reading.target_body].Shift(p_Wcm - X_WB.translation())
        V_C = velocities[self._cup_body_index].Shift(p_Wcm - X_WC.translation())
        v_rel = V_B.translational() - V_C.translational()
        w_rel = V_B.rotational() - V_C.rotational()
        mass = self._mass[reading.target_body]
        rate = p.grip_gain / self._time_step
        # a lip gap still open within the seal tolerance is drawn shut at up to draw_speed
        axis_W = X_WT.rotation().col(2)
        closing = min(p.draw_speed, max(reading.contact_distance, 0.0) * rate)
        v_rel = v_rel + closing * axis_W
        f_W = -mass * rate * v_rel
        tau_W = -(R_WB @ inertia_B @ R_WB.T) @ (rate * w_rel)
        # integral action: the load the clutter, the lip contact or the cup's acceleration puts on the
        # target (which a damper of gain m / h on a 1 g film would only resist by drifting at
        # load * h / m) is learned over a few steps, once per plant step
        t = context.get_time()
        memory = self.memory(context)
        memo = memory.grip
        if memo is None or memo[0] != reading.target_body or t < memo[1] or t - memo[1] > 2.5 * self._time_step:
            bias_f, bias_tau = -mass * self._gravity_W, np.zeros(3)
        elif t > memo[1]:
            bias_f, bias_tau = memo[2] + p.grip_integral * memo[4], memo[3] + p.grip_integral * memo[5]
        else:
            bias_f, bias_tau = memo[2], memo[3]
        f_W, tau_W = f_W + bias_f, tau_W + bias_tau
        # capacity in the tip frame T (+z out of the cup: a pull on the target is along -z)
        R_WT = X_WT.rotation().matrix()
        p_WTo = X_WT.translation()
        tau_T = R_WT.T @ (tau_W + _cross3(p_Wcm - p_WTo, f_W))  # about the lip centre
        f_T = R_WT.T @ f_W
        hold = reading.force
        f_T[2] = min(max(float(f_T[2]), -hold), 0.0)  # the vacuum only pulls; a push is left to the contact
        shear = math.hypot(f_T[0], f_T[1])
        if shear > p.friction * hold:
            f_T[:2] *= p.friction * hold / shear
        peel = math.hypot(tau_T[0], tau_T[1])
        if peel > hold * p.radius:
            tau_T[:2] *= hold * p.radius / peel
        twist = p.friction * hold * p.radius
        tau_T[2] = min(max(float(tau_T[2]), -twist), twist)
        f_out, tau_out = R_WT @ f_T, R_WT @ tau_T
        # the bias keeps what the capacity allows (no wind-up beyond it), expressed at the centre of mass
        tau_cm = tau_out - _cross3(p_Wcm - p_WTo, f_out)
        if memo is None or t != memo[1] or memo[0] != reading.target_body:
            memory.grip = (reading.target_body, t, bias_f, bias_tau, f_out - bias_f, tau_cm - bias_tau)
        return f_out, tau_out, p_WTo

    def _draw_limit(self, context, target_body: int, X_WT, p_WN, direction_W, X_WB, X_WC) -> float:
        """Largest pull that keeps the target's approach speed to the lip at most ``draw_speed``
        within one step (module docstring, item 8); unlimited without the velocities input."""
        mass = self._mass.get(target_body)
        if mass is None or not self._time_step > 0 or not self._velocities.HasValue(context):
            return math.inf
        velocities = self._velocities.Eval(context)
        v_N = velocities[target_body].Shift(p_WN - X_WB.translation()).translational()
        v_T = velocities[self._cup_body_index].Shift(X_WT.translation() - X_WC.translation()).translational()
        approach = float((v_N - v_T) @ direction_W)  # > 0: the target surface moves toward the lip
        return mass * max(self._params.draw_speed - approach, 0.0) / self._time_step

    def _force_pair(self, context, target_body: int, target_frame, p_WN, f_target_W, tau_target_W=None, X_WB=None,
                    X_WC=None) -> list:
        """``f_target_W`` (and moment ``tau_target_W``) on the target at p_WN and the opposite wrench on
        the cup at the same point (action-reaction)."""
        tau = np.zeros(3) if tau_target_W is None else np.asarray(tau_target_W, float)
        forces = []
        if target_body != self._world_index:
            if X_WB is None:
                X_WB = self._query.Eval(context).GetPoseInWorld(target_frame)
            on_target = ExternallyAppliedSpatialForce()
            on_target.body_index = _body_index(target_body)
            on_target.p_BoBq_B = X_WB.inverse() @ p_WN
            on_target.F_Bq_W = SpatialForce(tau, f_target_W)
            forces.append(on_target)
        on_cup = ExternallyAppliedSpatialForce()
        on_cup.body_index = _body_index(self._cup_body_index)
        if X_WC is None:
            X_WC = self._query.Eval(context).GetPoseInWorld(self._cup_frame_id)
        on_cup.p_BoBq_B = X_WC.inverse() @ p_WN
        on_cup.F_Bq_W = SpatialForce(-tau, -f_target_W)
        forces.append(on_cup)
        return forces

    def _blow_off(self, context, reading: SuctionReading, terms) -> list:
        """Release pulse: air blown out of the cup pushes a (light, clinging) target off the lip with
        ``blow_off_fraction * P * A`` along the cup axis (the jet leaves the cup along it, so a
        target caught on the lip over a dip or a seam is pushed straight off, not sideways), fading
        with the distance of its nearest lip-ring or centre point like the vacuum."""
        p = self._params
        if terms is None or reading.target_body in (-1, self._world_index):
            return []
        X_WT, target_frame, p_WN, _, deepest, _, X_WB, X_WC = terms
        closeness = float(np.clip(1.0 - max(deepest, 0.0) / p.max_gap, 0.0, 1.0))
        # the same stability bound as the pull: a spring of at most the bounded stiffness over max_gap
        limit = self._max_stiffness.get(reading.target_body, math.inf) * p.max_gap
        magnitude = min(p.blow_off_fraction * p.max_force, limit) * closeness
        if magnitude <= 0.0:
            return []
        axis_W = X_WT.rotation().col(2)  # +z of the tip frame: out of the cup, toward the target
        return self._force_pair(context, reading.target_body, target_frame, p_WN, magnitude * axis_W, None, X_WB, X_WC)

    # -- output ports ----------------------------------------------------------------------------
    def _calc_forces(self, context, output):
        output.set_value(self._applied.Eval(context)[0])

    def _calc_quality(self, context, output: BasicVector):
        output.SetAtIndex(0, self._geometry.Eval(context)[0].seal_quality)

    def _calc_attached(self, context, output: BasicVector):
        reading = self._applied.Eval(context)[1]
        held = reading.force > 0.0 and reading.target_body not in (-1, self._world_index)
        output.SetAtIndex(0, float(reading.target_body) if held else NO_BODY)

    def _calc_gap(self, context, output: BasicVector):
        output.SetAtIndex(0, self._geometry.Eval(context)[0].center_gap)

    def _calc_contact(self, context, output: BasicVector):
        output.SetAtIndex(0, self._geometry.Eval(context)[0].contact_distance)


def _cross3(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """a x b for two 3-vectors: np.cross's axis handling costs more than the product itself, and the
    grip takes two of them at every plant step while an object is held."""
    a0, a1, a2 = a.tolist()
    b0, b1, b2 = b.tolist()
    return np.array((a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0))


@functools.cache
def _body_index(i: int):
    from pydrake.multibody.tree import BodyIndex

    return BodyIndex(int(i))
