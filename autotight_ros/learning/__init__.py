"""Learning of redundant constraints (paper 000 IV-V): AutoTight, AutoTemplate, template files.

Run-time users need only :mod:`autotight_ros.learning.templates` (``load_templates``,
``TemplateSet.apply``) and :mod:`autotight_ros.learning.provider` (``TemplateConstraints``, which
registers the ``"templates"`` constraint set); they do not need CVXPY themselves. Learning:
``autotight`` (nullspace), ``autotemplate`` (variable groups), ``reduce`` (eq 25), ``cli``
(``autotight-learn``). See docs/learning.md.
"""
