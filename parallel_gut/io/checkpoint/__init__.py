"""Checkpoints: the complete state of a run, independent of the partition that wrote it.

A checkpoint written on N ranks restarts on any number of ranks (and on N exactly as before):
every saved value is stored with a *key* that names its degree of freedom independently of
the partition, and a restart looks its own local dofs up among the saved keys.

* :mod:`.fields` -- what a component hands over: :class:`Field` s (:func:`on_dofs`,
  :func:`on_nodes`), its values and its function space;
* :mod:`.keys` -- the partition-independent key of every dof (:func:`entry_keys`);
* :mod:`.fingerprints` -- which mesh and which partition wrote a checkpoint;
* :mod:`.layout` -- the files on disk (format 2, and format 1 of earlier versions) and when
  a checkpoint is complete;
* :mod:`.writer` -- :func:`save`, crash-safe: a temporary folder swapped in by renames, so a
  kill at any instant leaves the new checkpoint or the one before;
* :mod:`.reading` -- :func:`reader` -> :class:`Restored` (remapped to this rank's dofs),
  :func:`restored` (a component's arrays back, from disk or from its own in-memory dict),
  :func:`find`, :func:`exists`, :func:`load`.

The rest of the package uses this package's names only (``from parallel_gut.io import
checkpoint``, then ``checkpoint.save``, ``checkpoint.reader``, ...).
"""
# (fingerprint, PREVIOUS: names of the single-module version, kept importable from here)
from parallel_gut.io.checkpoint.fields import Field, on_dofs, on_nodes
from parallel_gut.io.checkpoint.fingerprints import (fingerprint, mesh_fingerprint,
                                                     partition_fingerprint)
from parallel_gut.io.checkpoint.keys import entry_keys
from parallel_gut.io.checkpoint.layout import BACKEND, FORMAT, PREVIOUS, CheckpointError
from parallel_gut.io.checkpoint.reading import Restored, exists, find, load, reader, restored
from parallel_gut.io.checkpoint.writer import save

__all__ = ["CheckpointError", "Field", "on_dofs", "on_nodes", "restored", "entry_keys",
           "mesh_fingerprint", "partition_fingerprint", "save", "reader", "load", "find", "exists",
           "Restored", "FORMAT", "BACKEND"]
