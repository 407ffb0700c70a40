"""The judge of a sorting trial: a pure function from what the trial observed and how it ended to its record.

``judge_trial(spec, observation, end, config, segmenter_name)`` reads nothing from a simulator: the
``Observation`` (the ground truth as the robot looked: classes and object instances per pixel, where each
object lay) and the ``TrialEnd`` (where the objects came to rest, whether inside the place bin, the
planner's final status and which object the cup held) decide the outcome:

- *recognized*: the grasp point lay on the contaminant and its predicted class was the contaminant's;
- *grasp success*: the contaminant ended inside the place bin;
- a failed attempt's ``failure_category`` (``drake_systems.failures.Failure``) blames the first stage that
  lost it: a pick on a paper-only scene is a false positive, a grasp point off the contaminant is a
  perception error (``grasp off target``, naming what the point lay on) whatever planning or suction
  made of it afterwards, then the planner's or the cup's own verdict, then running out of time, picking
  another object or releasing the contaminant outside the bin.

``SortingTrial.judge`` gathers the two from the final context and calls it.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np

from drake_systems.failures import UNCLASSIFIED, Failure, describe
from drake_systems.record import TrialRecord
from wastegan.classes import BACKGROUND, CLASS_NAMES


@dataclasses.dataclass(frozen=True)
class TrialEnd:
    """How a trial ended, read once from its final context."""

    final_positions: list[np.ndarray]  # p_W of every scene object (spec order)
    in_place_bin: list[bool]  # per object: inside the place bin
    status: Any  # the planner's PlannerStatus (phase, grasp, failure, timings)
    held_object: int | None  # scene object the cup held while lifting (None: none)
    sim_time: float  # simulated time at the end


def contaminant_index(spec) -> int | None:
    """Index of the scene's contaminant (the first object that is not background), None if none."""
    return next((i for i, o in enumerate(spec.objects) if o.class_id != BACKGROUND), None)


def grasp_location(spec, grasp, grasp_object: int | None) -> str:
    """What a grasp point lies on, from the ground truth: an object (paper or another one) by its instance
    at the pixel, else the static cell by where the 3-D point is (bin floor, wall, outside)."""
    if grasp_object is not None:
        class_id = spec.objects[grasp_object].class_id
        what = "paper" if class_id == BACKGROUND else f"another object ({CLASS_NAMES[class_id]})"
        return f"{what}, object {grasp_object}"
    if grasp.point_W is None:
        return "no object (no 3-D point to say which part of the cell)"
    surface = spec.surface
    x, y, z = (float(c) for c in grasp.point_W)
    offset = np.abs(np.array([x, y]) - np.asarray(surface.work_center, float))
    half = np.asarray(surface.work_size, float) / 2.0
    inside = bool((offset < half).all())
    within_walls = surface.wall_height > 0 and bool((offset < half + surface.wall_thickness + 0.01).all())
    where = f"at {x:.3f}, {y:.3f}, {z:.3f} m"
    if inside and z < surface.height + 0.01:
        return f"the bin floor ({where})"
    if inside or within_walls:
        return f"a bin wall ({where})"
    return f"the table or cell outside the bin ({where})"


def _failure(spec, config, observation, end: TrialEnd, grasp, grasp_object, contaminant, success):
    """(category, detail) of the attempt: None, None for the right outcome (module docstring's order)."""
    memory = end.status
    held = end.held_object
    phase = getattr(memory.phase, "value", memory.phase)
    failure = getattr(memory, "failure", None)
    category = failure.value if failure is not None else (UNCLASSIFIED if memory.reason else None)
    detail = getattr(memory, "detail", None) if failure is not None else memory.reason
    target_class = None if contaminant is None else spec.objects[contaminant].class_id
    if contaminant is None and grasp is None:
        return None, None  # paper only and nothing picked: the right outcome
    if contaminant is None:
        # a pick on a paper-only scene is a false positive whatever became of it afterwards
        what = f"object {held} lifted" if held is not None else "nothing lifted" + (
            f" ({category}: {detail})" if category else "")
        return Failure.FALSE_POSITIVE.value, (
            f"grasp at pixel {tuple(int(x) for x in grasp.pixel)} predicted {CLASS_NAMES[int(grasp.class_id)]} "
            f"on {'object ' + str(grasp_object) if grasp_object is not None else 'no object'}; {what}")
    if success:
        return None, None
    if grasp is not None and grasp_object != contaminant:
        # perception chose a point off the contaminant: whatever planning or suction made of it, the
        # attempt was lost at perception (the planner's or cup's own verdict stays in the detail)
        after = f"; then {category}: {detail}" if category else ""
        return Failure.GRASP_OFF_TARGET.value, (
            f"grasp at pixel {tuple(int(x) for x in grasp.pixel)} predicted {CLASS_NAMES[int(grasp.class_id)]} "
            f"on {grasp_location(spec, grasp, grasp_object)}; the contaminant is object {contaminant} "
            f"({CLASS_NAMES[target_class]}){after}")
    if category is None and not memory.finished:
        return Failure.OUT_OF_TIME.value, f"in phase {phase} after {config.max_trial_time:g} s"
    if category is None:
        if held is not None and held != contaminant:
            return Failure.WRONG_OBJECT.value, (
                f"picked object {held} ({CLASS_NAMES[spec.objects[held].class_id]}), the contaminant is "
                f"object {contaminant} ({CLASS_NAMES[target_class]})")
        b = config.place_bin
        p = end.final_positions[contaminant]
        return Failure.MISSED_BIN.value, (
            f"released; the contaminant came to rest at {np.round(p, 3).tolist()}, the place bin's inside "
            f"spans x {b.center[0] - b.inner_size[0] / 2:.3f}..{b.center[0] + b.inner_size[0] / 2:.3f}, "
            f"y {b.center[1] - b.inner_size[1] / 2:.3f}..{b.center[1] + b.inner_size[1] / 2:.3f}, "
            f"z <= {b.wall_height:g}")
    return category, detail


def trial_timings(observation, end: TrialEnd, success: bool, wall: dict[str, float] | None) -> dict[str, Any]:
    """Wall seconds per stage (with ``wall``, the caller's: build, settle, execute_and_perceive, total) and
    the simulated times: the attempt's, the settle's and a successful pick's cycle (first image to release)."""
    memory = end.status
    settled = observation.settled
    released = (memory.phase_times or {}).get("RELEASE")
    perceive = observation.perceive_s if observation.perceive_s is not None else memory.perceive_s
    timings: dict[str, Any] = {"perceive": perceive, "plan": memory.plan_s}
    if wall is not None:
        # perception ran inside the execute loop only when the observation did not run it
        inside = memory.perceive_s if observation.perceive_s is None else 0.0
        timings = {"build": wall["build"], "settle": wall["settle"], **timings,
                   "execute": max(wall["execute_and_perceive"] - inside - memory.plan_s, 0.0), "total": wall["total"]}
    return {**timings, "sim_time": end.sim_time - observation.time,
            "settle_sim_time": None if settled is None else settled.time,
            "cycle_sim_time": released - observation.time if success and released is not None else None}


def judge_trial(spec, observation, end: TrialEnd, config, segmenter_name: str, *, seed: int | None = None,
                contaminant_class: int | None = None, paper_only: bool | None = None,
                wall: dict[str, float] | None = None) -> TrialRecord:
    """The TrialRecord of one attempt (module docstring)."""
    memory = end.status
    initial = observation.initial_positions
    objects = [{"index": i, "class_id": o.class_id, "class_name": CLASS_NAMES[o.class_id], "mesh_seed": o.mesh_seed,
                "initial_position": initial[i].round(4).tolist(),
                "final_position": end.final_positions[i].round(4).tolist(), "in_place_bin": end.in_place_bin[i]}
               for i, o in enumerate(spec.objects)]
    contaminant = contaminant_index(spec)
    grasp = memory.grasp
    grasp_object = None
    if grasp is not None:
        u, v = grasp.pixel
        index = int(observation.gt_instances[v, u])
        grasp_object = index if index >= 0 else None
    target_class = None if contaminant is None else spec.objects[contaminant].class_id
    recognized = bool(grasp is not None and contaminant is not None and grasp_object == contaminant
                      and grasp.class_id == target_class)
    success = bool(contaminant is not None and objects[contaminant]["in_place_bin"])
    category, detail = _failure(spec, config, observation, end, grasp, grasp_object, contaminant, success)
    settled = observation.settled
    held = end.held_object
    return TrialRecord(
        seed=int(spec.seed if seed is None else seed), contaminant_class=target_class,
        paper_only=bool(contaminant is None if paper_only is None else paper_only), scene=objects,
        target_class=target_class, grasp=None if grasp is None else grasp.to_dict(), picked=grasp is not None,
        predicted_class=None if grasp is None else int(grasp.class_id), grasp_object=grasp_object,
        grasp_object_class=None if grasp_object is None else spec.objects[grasp_object].class_id,
        recognized=recognized, grasp_success=success, held_object=held, failure_reason=describe(category, detail),
        final_phase=str(getattr(memory.phase, "value", memory.phase)),
        timings=trial_timings(observation, end, success, wall), segmenter=segmenter_name,
        settled=True if settled is None else bool(settled.settled), failure_category=category,
        failure_detail=detail, lifted=held is not None,
        settle_retries=0 if settled is None else int(getattr(settled, "retries", 0)),
        paper_share=None if observation.paper_share is None else round(observation.paper_share, 4))
