"""Constraint sets of the relaxation (below the estimators, used by them and by the learner):
primary / analytic / learned-template providers (``providers``, ``template_provider``), template
application and pruning (``apply``), one template (``template``, ``poly_matrix``, ``parameters``)
and the versioned template file format with its validation (``templates``). No registry, no
import side effects."""
