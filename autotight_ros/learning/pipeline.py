"""AutoTemplate end to end for one :class:`~autotight_ros.learning.specs.LearningSpec`:
example problem -> templates (V-A..C) -> sufficient subset (V-D) -> :class:`TemplateSet` + report.

``seconds`` is the learning time of table III: ``t_n + t_a + t_s + t_r`` (nullspaces, template
application, tightness checks including the example problem's local solve, reduction by eq 25 and
bisection), measured in-process (module imports excluded). The extra solves of the tightness study
plot are reported separately as ``t_study``.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from autotight_ros.constraints.templates import TemplateSet
from autotight_ros.learning.autotemplate import (
    GroupResult,
    TemplateLearning,
    group_layout,
    learn_templates,
)
from autotight_ros.learning.autotight import learn_constraints
from autotight_ros.learning.reduce import Reduction, reduce_constraints, tightness_study
from autotight_ros.learning.specs import LearningSpec
from autotight_ros.learning.tightness import (
    LEARNING_SDP_SETTINGS,
    LEARNING_THRESHOLDS,
    ToySetup,
    check_tightness,
    make_setup,
)
from autotight_ros.sdp import TightnessThresholds


@dataclass
class LearningRun:
    spec: LearningSpec
    setup: ToySetup
    learning: TemplateLearning
    reduction: Reduction | None
    study: list
    template_set: TemplateSet
    report: dict


def run_learning(
    spec: LearningSpec,
    seed: int = 0,
    progress: Callable[[str], None] | None = None,
    study: bool = True,
    thresholds: TightnessThresholds | None = None,
) -> LearningRun:
    """Learn, reduce and package the templates of ``spec`` (deterministic given ``seed``)."""
    thresholds = thresholds or LEARNING_THRESHOLDS
    say = progress or (lambda msg: None)
    rng = np.random.default_rng(seed)
    t0 = time.perf_counter()
    setup = make_setup(
        spec.lifter, spec.simulate, spec.local_solve, rng, settings=spec.sdp_settings
    )
    t_setup = time.perf_counter() - t0
    say("example problem ready")
    if spec.mode == "autotight":
        learning = _autotight_as_learning(spec, setup, rng, thresholds)
    else:
        learning = learn_templates(
            setup,
            spec.groups,
            rng,
            parameter_lifting=spec.parameter_lifting,
            use_primary=spec.use_primary,
            target=spec.target,
            thresholds=thresholds,
            keep_data=True,
            progress=say,
        )
    say(f"{learning.n_found} constraints found")
    reduction = None
    if learning.final is not None and learning.final.cost_tight:
        reduction = reduce_constraints(setup, learning.constraints, thresholds)
        say(f"reduced: cost-tight with {reduction.k_cost}, rank-tight with {reduction.k_rank}")
    t_r = reduction.seconds if reduction else 0.0
    t1 = time.perf_counter()
    study_points = (
        tightness_study(setup, learning.constraints, reduction, thresholds=thresholds)
        if (study and reduction is not None)
        else []
    )
    t_study = time.perf_counter() - t1
    say("tightness study done")

    sufficient = reduction.sufficient(spec.target) if reduction else None
    used = (
        set(range(len(learning.templates)))
        if sufficient is None or not learning.templates
        else {learning.sources[i] for i in sufficient}
    )
    weights = {}
    if reduction is not None:
        for i, lam in enumerate(reduction.lam):
            src = learning.sources[i]
            weights[src] = max(weights.get(src, 0.0), abs(float(lam)))
    for k, tpl in enumerate(learning.templates):
        tpl.sufficient = k in used
        tpl.weight = weights.get(k, float("nan"))

    timings = dict(learning.timings)
    timings["t_s"] += t_setup
    timings["t_r"] = t_r
    seconds = timings["t_n"] + timings["t_a"] + timings["t_s"] + timings["t_r"]
    final = learning.final
    k_suff = None if sufficient is None else len(sufficient)
    suff_eval = reduction.evaluations.get(k_suff) if (reduction and k_suff is not None) else None
    counts = {
        "n_templates": len(learning.templates),
        "n_templates_sufficient": len(used),
        "n_found": learning.n_found,
        "n_sufficient": None if k_suff is None else k_suff + 1,
        "n_sufficient_cost": None
        if not reduction or reduction.k_cost is None
        else reduction.k_cost + 1,
        "n_sufficient_rank": None
        if not reduction or reduction.k_rank is None
        else reduction.k_rank + 1,
    }
    report = {
        "name": spec.name,
        "problem": spec.problem,
        "lifting": spec.lifting,
        "seed": seed,
        "setup": spec.setup_info,
        "target": spec.target,
        "n_found": counts["n_found"],
        "n_sufficient": counts["n_sufficient"],
        "cost_tight": bool(final.cost_tight) if final else False,
        "rank_tight": bool(final.rank_tight) if final else False,
        "svr": None if final is None else _num(final.svr),
        "rdg": None if final is None else _num(final.rdg),
        "svr_sufficient": None if suff_eval is None else _num(suff_eval.svr),
        "rdg_sufficient": None if suff_eval is None else _num(suff_eval.rdg),
        "seconds": seconds,
        **{k: float(v) for k, v in timings.items()},
        "t_study": t_study,
        "counts": counts,
        "dimensions_per_group": [int(g.nullspace.n_rows) for g in learning.groups],
        "nullspace_per_group": [int(g.nullspace.dim) for g in learning.groups],
        "groups_used": learning.groups_used,
        "l1_status": reduction.l1_status if reduction else "not run (not cost-tight)",
        "checks": [None if c is None else _clean(c.to_dict()) for c in learning.checks],
        "study": [
            _clean(
                {
                    "k": r.n_constraints,
                    "n_constraints_incl_A0": r.n_constraints + 1,
                    "rdg": r.rdg,
                    "svr": r.svr,
                    "cost_tight": r.cost_tight,
                    "rank_tight": r.rank_tight,
                }
            )
            for r in study_points
        ],
        "thresholds": dataclasses.asdict(thresholds),
    }
    lifter = spec.lifter
    template_set = TemplateSet(
        name=spec.name,
        problem=spec.problem,
        lifting=spec.lifting,
        templates=learning.templates,
        variables=dict(lifter.var_dims),
        parameters=dict(lifter.param_dims),
        parameter_lifting=spec.parameter_lifting,
        variable_groups=[g.to_json() for g in spec.groups],
        groups_used=learning.groups_used,
        solver={
            "sdp": dataclasses.asdict(spec.sdp_settings or LEARNING_SDP_SETTINGS),
            "l1_gap_rel": 1e-1,
            "solver": "clarabel",
        },
        thresholds=dataclasses.asdict(thresholds),
        seed=int(seed),
        setup=dict(spec.setup_info),
        counts=counts,
        learning_seconds=seconds,
        timings=timings,
    )
    return LearningRun(spec, setup, learning, reduction, study_points, template_set, report)


def _autotight_as_learning(spec, setup, rng, thresholds) -> TemplateLearning:
    """AutoTight (IV) on the whole example (no templates: the constraints are specific to its
    landmarks), packaged like an AutoTemplate result so reporting is shared."""
    lifter = setup.lifter
    known = lifter.get_A_primary() if spec.use_primary else None
    learned = learn_constraints(lifter, rng, known=known)
    t0 = time.perf_counter()
    final = check_tightness(setup, learned.constraints, thresholds)
    t_s = time.perf_counter() - t0
    group = GroupResult(
        spec.groups[0],
        group_layout(lifter, spec.groups[0]),
        [()],
        learned.nullspace,
        learned.n_known,
        [],
        learned.seconds,
    )
    return TemplateLearning(
        [],
        learned.constraints,
        list(range(len(learned.constraints))),
        [group],
        [final],
        final,
        1,
        {"t_n": learned.seconds, "t_a": 0.0, "t_s": t_s},
    )


def _num(v):
    v = float(v)
    return v if np.isfinite(v) else None


def _clean(d: dict) -> dict:
    return {k: (_num(v) if isinstance(v, float) else v) for k, v in d.items()}
