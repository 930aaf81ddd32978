"""The distributed runtime: every robot's controller its own process, over a real middleware.

:mod:`~corral.runtime.messages` (what is sent) and :mod:`~corral.runtime.transport`
(the one small interface every transport implements, and the in-process bus).
"""
