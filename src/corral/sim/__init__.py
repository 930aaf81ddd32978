"""The simulator: stages, plants, the GCC stages, the loop, the recorder and the result.

Stages (:mod:`.stages`), plants and actuators (:mod:`.plants`), the GCC stages
(:mod:`.gcc`), the loop (:mod:`.engine`), the recorder, the result and its
metrics.
"""
