"""Shared autonomy's parts: intent inference (:mod:`.intent`), the arbitration rules
(:mod:`.arbitration`), the two NMPC-driven sides of an arbitration (:mod:`.sides`) and
the pick-up task's expert and assistance (:mod:`.grasping`). The policy that puts them
together is :class:`policies.blending.SharedAutonomyPolicy`."""
