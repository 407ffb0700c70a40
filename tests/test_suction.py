"""Suction model: lifts a light flat object; fails on a heavy one and on strongly curved surfaces."""

import math

import numpy as np
import pytest
from pydrake.geometry import AddContactMaterial, Box, Cylinder, HalfSpace, ProximityProperties, Sphere
from pydrake.math import RigidTransform, RollPitchYaw
from pydrake.multibody.plant import AddMultibodyPlant, CoulombFriction, MultibodyPlantConfig
from pydrake.multibody.tree import FixedOffsetFrame, PdControllerGains, PrismaticJoint, SpatialInertia
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import TrajectorySource
from pydrake.trajectories import PiecewisePolynomial

from drake_systems.suction import SuctionParams, SuctionSystem, add_suction_cup


def _contact():
    props = ProximityProperties()
    AddContactMaterial(dissipation=10.0, point_stiffness=5e3, friction=CoulombFriction(0.6, 0.5), properties=props)
    return props


def lift_trial(shape, mass, X_obj, top_z, params=None, release_at=None, velocities=True, keep=False):
    """A cup on a vertical PD-driven carriage descends onto the object, sucks, lifts 0.15 m.
    Returns (lift of the object in m, last seal quality, attached body output); ``velocities``
    connects the suction's optional body-velocity input (the draw-speed limit); ``keep`` appends
    (suction system, its context) at the end."""
    builder = DiagramBuilder()
    plant, scene_graph = AddMultibodyPlant(MultibodyPlantConfig(time_step=0.002, discrete_contact_approximation="sap"),
                                           builder)
    plant.RegisterCollisionGeometry(plant.world_body(), RigidTransform(), HalfSpace(), "floor", _contact())
    rig = plant.AddModelInstance("rig")
    carriage = plant.AddRigidBody("carriage", rig, SpatialInertia.SolidBoxWithMass(1.0, 0.05, 0.05, 0.05))
    joint = plant.AddJoint(PrismaticJoint("z", plant.world_frame(), carriage.body_frame(), [0, 0, 1]))
    plant.AddJointActuator("z_motor", joint).set_controller_gains(PdControllerGains(p=2e4, d=500))
    down = RigidTransform(RollPitchYaw(np.pi, 0, 0), [0, 0, 0])  # cup axis pointing down
    flange = plant.AddFrame(FixedOffsetFrame("flange", carriage.body_frame(), down))
    cup = add_suction_cup(plant, flange, params)
    obj = plant.AddRigidBody("object", plant.AddModelInstance("objects"),
                             SpatialInertia.SolidSphereWithMass(mass, 0.03))
    plant.RegisterCollisionGeometry(obj, RigidTransform(), shape, "object", _contact())
    plant.Finalize()
    suction = builder.AddSystem(SuctionSystem(plant, cup, robot_models=[rig]))
    builder.Connect(scene_graph.get_query_output_port(), suction.get_query_input_port())
    builder.Connect(suction.GetOutputPort("spatial_forces"), plant.get_applied_spatial_force_input_port())
    if velocities:
        builder.Connect(plant.get_body_spatial_velocities_output_port(), suction.get_body_velocities_input_port())
    L = cup.params.length
    above, touch = top_z + L + 0.03, top_z + L - 0.001
    heights = PiecewisePolynomial.FirstOrderHold([0, 0.4, 0.8, 1.6, 2.0], np.array([[above, touch, touch, above + 0.12,
                                                                                      above + 0.12]]))
    carriage_source = builder.AddSystem(TrajectorySource(heights, output_derivative_order=1))
    builder.Connect(carriage_source.get_output_port(), plant.get_desired_state_input_port(rig))
    schedule = ([0, 0.6, 5], [[0, 1, 1]]) if release_at is None else \
        ([0, 0.6, release_at, release_at + 0.1, 5], [[0, 1, -1, 0, 0]])  # on, blow-off pulse, off
    vacuum = builder.AddSystem(TrajectorySource(PiecewisePolynomial.ZeroOrderHold(schedule[0], np.array(schedule[1]))))
    builder.Connect(vacuum.get_output_port(), suction.get_command_input_port())
    diagram = builder.Build()
    context = diagram.CreateDefaultContext()
    plant_context = plant.GetMyMutableContextFromRoot(context)
    plant.SetPositions(plant_context, rig, [above])
    plant.SetFreeBodyPose(plant_context, obj, X_obj)
    Simulator(diagram, context).AdvanceTo(2.0 if release_at is None else release_at + 0.5)
    z = plant.EvalBodyPoseInWorld(plant_context, obj).translation()[2]
    suction_context = suction.GetMyContextFromRoot(context)
    result = (z - X_obj.translation()[2], suction.GetOutputPort("seal_quality").Eval(suction_context)[0],
              suction.GetOutputPort("attached_body").Eval(suction_context)[0])
    return (*result, (suction, suction_context)) if keep else result


def test_lifts_a_light_flat_object():
    lift, quality, attached = lift_trial(Box(0.1, 0.1, 0.01), 0.1, RigidTransform([0, 0, 0.005]), 0.01)
    assert lift > 0.10 and quality > 0.9 and attached >= 0


def test_the_memoized_lip_contact_matches_a_fresh_query():
    """While the cup carries its object the lip's contact geometry is reused from the last step (the
    lip has not moved on the target); it gives the reading and pull points that new queries give."""
    lift, _, _, (suction, context) = lift_trial(Box(0.1, 0.1, 0.01), 0.1, RigidTransform([0, 0, 0.005]), 0.01,
                                                keep=True)
    assert lift > 0.10
    reading, terms = suction.evaluate(context, with_force_terms=True)
    memory = suction.memory(context)  # kept in the Context: another Context has its own
    assert memory.contact is not None  # held: the lip touches its target, so the next step may reuse it
    assert suction.memory(suction.CreateDefaultContext()).contact is None
    memory.contact = None
    fresh, fresh_terms = suction.evaluate(context, with_force_terms=True)
    assert reading.target_body == fresh.target_body
    for field in ("seal_quality", "center_gap", "contact_distance", "tilt_deg"):
        assert getattr(reading, field) == pytest.approx(getattr(fresh, field), abs=2e-4), field
    for memo_part, fresh_part in zip(terms[5], fresh_terms[5]):  # pull points, normals, depths
        np.testing.assert_allclose(memo_part, fresh_part, atol=2e-4)


def test_release_drops_the_object():
    lift, _, attached = lift_trial(Box(0.1, 0.1, 0.01), 0.1, RigidTransform([0, 0, 0.005]), 0.01, release_at=1.8)
    assert lift < 0.01 and attached < 0  # lifted 0.15 m, then released with a blow-off pulse: back down


def test_lifts_and_releases_a_thin_light_film():
    """A 1.6 g, 4 mm film: the explicit pull is bounded for its mass, so it is drawn onto the lip
    and carried instead of being shot through it (and skewered on the lip), and it drops on release."""
    film = Box(0.2, 0.15, 0.004)
    lift, quality, attached = lift_trial(film, 0.0016, RigidTransform([0, 0, 0.002]), 0.004)
    assert lift > 0.10 and quality > 0.9 and attached >= 0
    lift, _, attached = lift_trial(film, 0.0016, RigidTransform([0, 0, 0.002]), 0.004, release_at=1.8)
    assert lift < 0.01 and attached < 0


def test_lifts_without_the_velocity_input():
    """The body-velocity input is optional (the stiffness bound alone keeps the pull stable)."""
    lift, quality, attached = lift_trial(Box(0.1, 0.1, 0.01), 0.1, RigidTransform([0, 0, 0.005]), 0.01,
                                         velocities=False)
    assert lift > 0.10 and quality > 0.9 and attached >= 0


def test_does_not_lift_an_object_heavier_than_the_vacuum_force():
    params = SuctionParams()
    mass = 1.5 * params.max_force / 9.81
    lift, _, _ = lift_trial(Box(0.1, 0.1, 0.01), mass, RigidTransform([0, 0, 0.005]), 0.01)
    assert lift < 0.01


@pytest.mark.parametrize("shape,X,top", [
    (Sphere(0.012), RigidTransform([0, 0, 0.012]), 0.024),  # radius of curvature below the cup's
    (Cylinder(0.010, 0.12), RigidTransform(RollPitchYaw(np.pi / 2, 0, 0), [0, 0, 0.010]), 0.020),  # thin rod side
])
def test_leaks_on_strongly_curved_surfaces(shape, X, top):
    lift, quality, attached = lift_trial(shape, 0.02, X, top)
    assert lift < 0.01 and quality < 0.5 and attached < 0


def test_flat_seal_and_lip_gap_geometry():
    """Closure is 1 within the seal tolerance and the force is pressure x area."""
    p = SuctionParams()
    assert p.max_force == pytest.approx(p.pressure * math.pi * p.radius**2)
    sphere_gap = math.hypot(p.radius, 0.012) - 0.012  # lip-to-sphere distance for the curved test
    assert sphere_gap > p.max_gap


def test_params_are_validated():
    with pytest.raises(ValueError, match="seal_tolerance"):
        SuctionParams(seal_tolerance=0.01, max_gap=0.005)
    with pytest.raises(ValueError, match="radius"):
        SuctionParams(radius=0.0)
    with pytest.raises(ValueError, match="draw_stiffness"):
        SuctionParams(draw_stiffness=2.0)
    with pytest.raises(ValueError, match="draw_speed"):
        SuctionParams(draw_speed=0.0)


def seal_over(shapes, X_WG, lip_height, tilt_deg=0.0):
    """Seal quality of a cup held still, axis down, its lip centre ``lip_height`` above the origin,
    over a fixed target body made of ``shapes`` posed by ``X_WG`` (a list)."""
    builder = DiagramBuilder()
    plant, scene_graph = AddMultibodyPlant(MultibodyPlantConfig(time_step=0.002), builder)
    target = plant.AddRigidBody("target", plant.AddModelInstance("objects"), SpatialInertia.SolidBoxWithMass(
        1.0, 0.1, 0.1, 0.1))
    plant.WeldFrames(plant.world_frame(), target.body_frame(), RigidTransform())
    for k, (shape, X) in enumerate(zip(shapes, X_WG)):
        plant.RegisterCollisionGeometry(target, X, shape, f"target_{k}", _contact())
    params = SuctionParams()
    rig = plant.AddModelInstance("rig")
    carrier = plant.AddRigidBody("carrier", rig, SpatialInertia.SolidBoxWithMass(1.0, 0.05, 0.05, 0.05))
    X_WF = RigidTransform(RollPitchYaw(np.pi + np.radians(tilt_deg), 0, 0), [0, 0, lip_height]) @ \
        RigidTransform([0, 0, -params.length])  # flange one cup length behind the lip, axis down
    plant.WeldFrames(plant.world_frame(), carrier.body_frame(), X_WF)
    cup = add_suction_cup(plant, carrier.body_frame(), params)
    plant.Finalize()
    suction = builder.AddSystem(SuctionSystem(plant, cup, robot_models=[rig]))
    builder.Connect(scene_graph.get_query_output_port(), suction.get_query_input_port())
    diagram = builder.Build()
    context = diagram.CreateDefaultContext()
    reading = suction.evaluate(suction.GetMyContextFromRoot(context))
    return reading


def _slab(tilt_deg):
    """A large slab whose top face is the plane through the origin tilted by ``tilt_deg`` about x."""
    R = RollPitchYaw(np.radians(tilt_deg), 0, 0)
    return [Box(0.3, 0.3, 0.02)], [RigidTransform(R, [0, 0, 0]) @ RigidTransform([0, 0, -0.01])]


@pytest.mark.parametrize("tilt_deg,seals", [(0.0, True), (5.0, True), (12.0, True), (25.0, False)])
def test_bellows_lip_conforms_to_a_tilt_within_its_limit(tilt_deg, seals):
    """A vertical cup over a flat face tilted by ``tilt_deg``, its lowest lip point touching: the
    bellows takes up tilts within ``conform_tilt_deg`` (15 deg), beyond it the excess opens the lip."""
    p = SuctionParams()
    r = p.radius
    height = r * math.tan(math.radians(tilt_deg)) + 0.0002  # lowest lip point 0.2 mm above the face
    reading = seal_over(*_slab(tilt_deg), height)
    if seals:
        assert reading.tilt_deg == pytest.approx(tilt_deg, abs=0.5)
        assert reading.seal_quality > 0.9
    else:
        assert reading.seal_quality < p.seal_threshold
        assert p.opening_at_tilt(tilt_deg) > p.seal_tolerance


def test_flat_face_seal_rises_as_the_cup_closes_in():
    far = seal_over(*_slab(0.0), 0.0055)
    near = seal_over(*_slab(0.0), 0.001)
    assert 0.0 < far.seal_quality < 0.5 < near.seal_quality == pytest.approx(1.0)


def test_step_edge_does_not_seal_at_any_tilt():
    """A 10 mm step under the lip centre (the edge of a box on the floor): no plane the lip can take
    fits both levels; a 5 mm step leaks partly (more than the bellows' own flex)."""
    def step(height):
        return [Box(0.15, 0.3, 0.02), Box(0.15, 0.3, 0.02 + height)], \
            [RigidTransform([-0.075, 0, -0.01]), RigidTransform([0.075, 0, -0.01 + height / 2])]
    for tilt, lip in ((0.0, 0.0102), (10.0, 0.008), (-10.0, 0.011)):
        assert seal_over(*step(0.010), lip, tilt).seal_quality < 0.5
    assert seal_over(*step(0.005), 0.0052).seal_quality < 0.9


def test_hold_force_is_vacuum_times_sealed_area_not_the_mass():
    """A 0.5 g film and a body of 30% of P A are both lifted (the hold does not scale with mass);
    the film is carried through a fast lift and let go on release."""
    p = SuctionParams()
    film = Box(0.2, 0.15, 0.004)
    lift, quality, attached = lift_trial(film, 0.0005, RigidTransform([0, 0, 0.002]), 0.004)
    assert lift > 0.10 and quality > 0.9 and attached >= 0
    lift, _, attached = lift_trial(film, 0.0005, RigidTransform([0, 0, 0.002]), 0.004, release_at=1.8)
    assert lift < 0.01 and attached < 0
    heavy = 0.3 * p.max_force / 9.81
    lift, quality, attached = lift_trial(Box(0.1, 0.1, 0.01), heavy, RigidTransform([0, 0, 0.005]), 0.01)
    assert lift > 0.10 and quality > 0.9 and attached >= 0
