"""Offline learning of redundant constraints (paper 000 IV-V): AutoTight (``autotight``),
AutoTemplate (``autotemplate``), eq-25 reduction (``reduce``), the ``autotight-learn`` CLI
(``cli``). Writes template files in the format of :mod:`autotight_ros.constraints.templates`;
nothing at run time imports this package. See docs/learning.md.
"""
