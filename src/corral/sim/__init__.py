"""The simulator: stages (:mod:`.stages`), plants and actuators (:mod:`.plants`),
the GCC stages (:mod:`.gcc`), the loop (:mod:`.engine`), the recorder, the
result and its metrics.
"""
