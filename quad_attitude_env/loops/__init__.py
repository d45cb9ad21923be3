"""Attitude loops of any policy: the plant and the margins of a discrete loop (:mod:`.plant`), any policy
linearized and closed around it (:mod:`.linear`), and its loop measured in flight (:mod:`.empirical`).

Policy-agnostic, so the evaluation computes every policy's margins without importing ``controllers`` or ``agents``
(which keep their old paths, ``controllers.linear`` and ``controllers.empirical_margins``, as aliases).
"""
