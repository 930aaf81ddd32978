"""Run records: a run's MCAP log, written from its log blocks as the run goes, and read back.

:class:`McapStream` is a block sink (:meth:`corral.sim.control.RunControl.watch`)
that writes every logged sample as ROS 2 messages (``mcap`` and
``mcap-ros2-support``) while the run goes; :func:`write_mcap` writes the same
file from a finished Result; :func:`read_mcap` rebuilds the Result from the
file alone.  ``corral run`` writes ``run.mcap`` into every run folder
(:mod:`corral.runs`; ``--no-mcap`` turns it off).  The topics are listed in
:mod:`corral.records.mcap`, the message definitions in :mod:`corral.records.msgdefs`.
"""

from __future__ import annotations

from .mcap import MISSING, McapStream, read_mcap, require, write_mcap

__all__ = ["MISSING", "McapStream", "read_mcap", "require", "write_mcap"]
