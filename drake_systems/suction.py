"""Suction cup: a cup body on the tool flange and a LeafSystem that applies the vacuum force.

Drake has no suction model, so the gripper is a force element of our own. Its model (per evaluation):

1. Lip ring. ``N`` points ``p_i = X_WT [r cos(2 pi i/N), r sin(2 pi i/N), 0]`` on the lip circle of
   radius ``r`` in the tip frame T (origin at the lip centre, +z along the approach, out of the cup).
2. Target. The nearest non-robot geometry to the lip centre, found with
   ``QueryObject.ComputeSignedDistanceToPoint`` (threshold ``max_gap``), names the target body.
3. Gaps. ``d_i`` = signed distance from ``p_i`` to the target body's geometries (``inf`` when no
   target surface lies within ``max_gap``: an edge overhang), ``d_c`` the same at the lip centre.
   Contact is compliant, so a pressed cup sinks slightly into its target; gaps are measured from the
   deepest point, ``g_i = d_i - min(d_c, min_j d_j, 0)``, so the seal depends on the surface's shape
   and not on how hard the cup presses (otherwise suction would pull a sphere into the cup and
   "seal" on it).
4. Closure per point: ``c_i = clip((max_gap - g_i) / (max_gap - seal_tolerance), 0, 1)``: the compliant
   lip closes gaps up to ``seal_tolerance`` completely and not at all beyond ``max_gap``.
5. Seal quality ``q = min_i c_i``: the vacuum leaks through the widest opening, so one open spot on
   the ring (a curved surface, an edge) spoils the whole seal. On a flat face every gap is equal, so
   ``q`` rises smoothly from 0 to 1 as the cup closes in: the force "falls off with the gap".
6. Vacuum force ``F = P * pi r^2 * q`` (pressure difference times cup area), pulling the target's
   nearest surface point N toward the lip centre along the outward surface normal at N; the equal
   and opposite force acts on the cup at the lip centre (action-reaction). Once the surface is drawn
   onto the lip, the pull fades over ``seat_depth`` past the lip plane (the cup's rigid support takes
   the load; see ``_forces``), and a ring of small contact spheres on the lip lets a held object rest
   on the whole ring instead of pivoting about one contact point.

A flat face seals when its lip gaps differ by less than ``seal_tolerance``; a sphere of radius R
leaves ``R - sqrt(R^2 - r^2)`` at the lip, a cylinder side that much across its axis, so strongly
curved, small or edge-straddling targets fail like on a real gripper, and heavy ones slip out once
their weight exceeds ``F``.

Cost: when the vacuum is off the force output is an empty list (no query). When on, it costs
``N + 1`` point queries per plant step (a few microseconds each) plus Python overhead; one cached
evaluation per step serves all output ports.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.geometry import AddContactMaterial, Cylinder, ProximityProperties, QueryObject, Sphere
from pydrake.math import RigidTransform
from pydrake.multibody.math import SpatialForce
from pydrake.multibody.plant import CoulombFriction, ExternallyAppliedSpatialForce
from pydrake.multibody.tree import SpatialInertia
from pydrake.systems.framework import BasicVector, LeafSystem, ValueProducer

NO_BODY = -1.0  # attached_body output when nothing is held


@dataclasses.dataclass
class SuctionParams:
    """Suction-cup geometry and vacuum model (SI units)."""

    radius: float = 0.015  # lip radius r (m)
    pressure: float = 60_000.0  # vacuum pressure difference P (Pa); F_max = P pi r^2 = 42 N at r = 15 mm
    max_gap: float = 0.006  # lip gap (m) at which a lip point no longer closes at all
    seal_tolerance: float = 0.003  # lip gap (m) the compliant lip closes completely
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

    def __post_init__(self):
        for name in ("radius", "pressure", "max_gap", "cup_length", "rod_length", "rod_radius", "mass"):
            if not getattr(self, name) > 0:
                raise ValueError(f"suction.{name} must be > 0, got {getattr(self, name)!r}")
        if not 0 <= self.seal_tolerance < self.max_gap:
            raise ValueError(f"suction.seal_tolerance must lie in [0, max_gap={self.max_gap}), "
                             f"got {self.seal_tolerance!r}")
        if not self.seat_depth > 0:
            raise ValueError(f"suction.seat_depth must be > 0, got {self.seat_depth!r}")
        if not 0 < self.lip_contact_radius < min(self.radius, self.cup_length) / 2:
            raise ValueError(f"suction.lip_contact_radius must lie in (0, min(radius, cup_length) / 2), "
                             f"got {self.lip_contact_radius!r}")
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
    center_gap: float = math.inf  # lip-centre distance to the target surface (m)
    force: float = 0.0  # holding force of the vacuum, P A q (N); 0 when the vacuum is off


class SuctionSystem(LeafSystem):
    """Vacuum force element of a suction cup (model in the module docstring).

    Inputs:  ``command`` (1: > 0.5 vacuum on, < -0.5 blow-off pulse, else off), ``query`` (SceneGraph
             query object).
    Outputs: ``spatial_forces`` (list[ExternallyAppliedSpatialForce], into the plant's applied
    spatial force input), ``seal_quality`` (1), ``attached_body`` (1: BodyIndex held by the vacuum, or
    -1), ``center_gap`` (1: lip-centre gap to the nearest surface, m; ``max_gap`` when none is near).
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
            self._body_geometries[i] = frozenset(geometries)
        self._world_index = int(world.index())
        angles = 2 * np.pi * np.arange(int(p.lip_points)) / int(p.lip_points)
        self._lip_T = np.stack([p.radius * np.cos(angles), p.radius * np.sin(angles),
                                np.zeros_like(angles)], axis=1)  # (N, 3) in T
        self._command = self.DeclareVectorInputPort("command", 1)
        self._query = self.DeclareAbstractInputPort("query", AbstractValue.Make(QueryObject()))
        # One geometric evaluation per context change (= per plant step), shared by all outputs; the
        # forces entry looks at the geometry only while the vacuum is on.
        self._geometry = self.DeclareCacheEntry("lip geometry", ValueProducer(
            allocate=lambda: AbstractValue.Make((SuctionReading(), None)),
            calc=lambda c, v: v.set_value(self.evaluate(c, with_force_terms=True))), {self._query.ticket()})
        self._applied = self.DeclareCacheEntry("vacuum forces", ValueProducer(
            allocate=lambda: AbstractValue.Make(([], SuctionReading())),
            calc=lambda c, v: v.set_value(self._forces(c))), {self._geometry.ticket(), self._command.ticket()})
        self.DeclareAbstractOutputPort(
            "spatial_forces", lambda: AbstractValue.Make([ExternallyAppliedSpatialForce()]), self._calc_forces,
            {self._applied.ticket()})
        self.DeclareVectorOutputPort("seal_quality", 1, self._calc_quality, {self._geometry.ticket()})
        self.DeclareVectorOutputPort("attached_body", 1, self._calc_attached, {self._applied.ticket()})
        self.DeclareVectorOutputPort("center_gap", 1, self._calc_gap, {self._geometry.ticket()})

    @property
    def params(self) -> SuctionParams:
        return self._params

    def get_command_input_port(self):
        return self._command

    def get_query_input_port(self):
        return self._query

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
        X_WT = query.GetPoseInWorld(self._cup_frame_id) @ self._X_CT
        p_WTo = X_WT.translation()
        center = self._nearest_target(query, p_WTo)
        if center is None:
            return (SuctionReading(center_gap=p.max_gap), None) if with_force_terms else \
                SuctionReading(center_gap=p.max_gap)
        center_distance, target, target_frame, center_result = center
        target_geoms = self._body_geometries[target]
        distances = np.full(len(self._lip_T), np.inf)  # signed lip distances to the target
        lip_W = X_WT.multiply(self._lip_T.T).T  # (N, 3)
        for i, p_W in enumerate(lip_W):
            for r in query.ComputeSignedDistanceToPoint(p_W, p.max_gap):
                if r.id_G in target_geoms:
                    distances[i] = min(distances[i], r.distance)
        # Contact is compliant, so a pressed cup sinks into the target a little; measure the gaps
        # from the deepest point so the seal depends on the surface's shape, not on the press depth.
        offset = min(center_distance, float(distances.min()), 0.0)
        gaps = distances - offset
        center_gap = center_distance - offset
        closure = np.clip((p.max_gap - gaps) / (p.max_gap - p.seal_tolerance), 0.0, 1.0)
        quality = float(closure.min())
        reading = SuctionReading(seal_quality=quality, target_body=target, center_gap=center_gap)
        if not with_force_terms:
            return reading
        p_WN = query.GetPoseInWorld(center_result.id_G) @ center_result.p_GN  # nearest target point
        deepest = min(center_distance, float(distances.min()))  # most-pressed point of lip and centre
        return reading, (X_WT, target_frame, p_WN, np.asarray(center_result.grad_W), deepest)

    def _forces(self, context) -> tuple[list, SuctionReading]:
        blow = self.blowing_off(context)
        if not (blow or self.vacuum_on(context)):
            return [], SuctionReading()
        reading, terms = self._geometry.Eval(context)
        reading = dataclasses.replace(reading)  # the cached geometry stays as it is
        if blow:
            return self._blow_off(context, reading, terms), SuctionReading(center_gap=reading.center_gap)
        if terms is None or reading.seal_quality <= 0.0:
            return [], reading
        X_WT, target_frame, p_WN, grad_W, deepest = terms
        # Seat: once the surface is drawn onto the lip the cup's rigid support takes the pull. Contact
        # here is compliant, so instead of letting the full pull press the object ever deeper into the
        # lip (thin sheets would end up skewered on it), the pull fades to zero as the most-pressed
        # point of lip and centre goes seat_depth past the lip plane: a stiff spring
        # (P A q / seat_depth) capped at P A q that holds the object on the ring.
        seat = float(np.clip(1.0 + deepest / self._params.seat_depth, 0.0, 1.0))
        reading.force = self._params.max_force * reading.seal_quality  # the vacuum's holding force
        magnitude = reading.force * seat
        # The pressure difference pulls the target's surface toward the lip centre: along the outward
        # surface normal at the nearest point N (= the distance gradient there). This line passes
        # through a cylinder's or sphere's axis, so suction centres a curved target under the cup
        # instead of rolling it away.
        return self._force_pair(context, reading.target_body, target_frame, p_WN, magnitude * grad_W), reading

    def _force_pair(self, context, target_body: int, target_frame, p_WN, f_target_W) -> list:
        """``f_target_W`` on the target at p_WN and the opposite force on the cup at the lip centre."""
        forces = []
        if target_body != self._world_index:
            X_WB = self._query.Eval(context).GetPoseInWorld(target_frame)
            on_target = ExternallyAppliedSpatialForce()
            on_target.body_index = _body_index(target_body)
            on_target.p_BoBq_B = X_WB.inverse() @ p_WN
            on_target.F_Bq_W = SpatialForce(np.zeros(3), f_target_W)
            forces.append(on_target)
        on_cup = ExternallyAppliedSpatialForce()
        on_cup.body_index = _body_index(self._cup_body_index)
        on_cup.p_BoBq_B = self._X_CT.translation()
        on_cup.F_Bq_W = SpatialForce(np.zeros(3), -f_target_W)
        forces.append(on_cup)
        return forces

    def _blow_off(self, context, reading: SuctionReading, terms) -> list:
        """Release pulse: air blown out of the cup pushes a (light, clinging) target off the lip with
        ``blow_off_fraction * P * A``, fading with the lip-centre gap like the vacuum."""
        p = self._params
        if terms is None or reading.target_body in (-1, self._world_index):
            return []
        _, target_frame, p_WN, grad_W, _ = terms
        magnitude = p.blow_off_fraction * p.max_force * float(np.clip(1.0 - reading.center_gap / p.max_gap, 0.0, 1.0))
        if magnitude <= 0.0:
            return []
        return self._force_pair(context, reading.target_body, target_frame, p_WN, -magnitude * grad_W)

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


def _body_index(i: int):
    from pydrake.multibody.tree import BodyIndex

    return BodyIndex(int(i))
