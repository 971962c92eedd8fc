"""The ranks' agreement on a collective write, reached within a bounded time by a rank whose
part of it failed.

A field file is written by collective library calls: dolfinx's XDMFFile (parallel HDF5 over
MPI-IO) and VTXWriter (ADIOS2, BP4 aggregation). When such a call fails on one rank only --
its disk quota, an HDF5 error on that rank, an ADIOS2 exception -- the failing rank returns
with an exception while the other ranks may still be inside the call, waiting in the
library's own communication for the rank that left. A blocking agreement after the call (an
allgather of the ranks' errors) then never completes: the failing rank waits in it for ranks
that wait in HDF5 for it. That hung a run for good.

So the agreement after each collective call is a non-blocking allgather of every rank's error
text on a communicator of its own (it cannot match a library collective), and:

* a rank whose part succeeded waits for it as long as it takes: it ends either with the
  errors of every rank or, when a rank failed and gave up waiting, with MPI_Abort from that
  rank (parallel_gut/cli.py ends the ranks of a failure that not all of them saw);
* a rank whose part failed waits at most :data:`WAIT_S`. If the others come, every rank
  knows every error and all raise alike; if they do not, they are still inside the call and
  :meth:`WriteAgreement.errors` says so (None): the caller raises on this rank alone, and
  the command line ends the others.

The agreement after one call is also the readiness before the next: no rank enters a
collective write while another one's previous part failed.

Measured on dolfinx 0.5.2 / HDF5 1.10.8 / Open MPI 4.1 (2 ranks, one XDMF file):

* a rank that raises at the start of ``write_function`` (the others call it): the others
  stay inside that call for good (a blocking agreement after it: a hang, no message);
* a rank whose file size limit (RLIMIT_FSIZE, a full disk or quota seen by that rank) is
  passed inside ``write_function``: that rank raises ("Failed to write HDF5 local dataset
  into hyperslab"), the others return from the same call normally -- and then wait for good
  in the next one, which is why the agreement is after every call, not after a whole output;
* after such a failure, ``close`` raises at once on the failed rank ("Failed to close HDF5
  file") and hangs on the others, and a file left open is closed by its C++ destructor at
  the interpreter's exit, which throws there (std::terminate, SIGABRT): a field file whose
  write failed anywhere is never closed, on any rank (``RunOutput.abort``).
"""
from __future__ import annotations

import time

import numpy as np

#: How long a rank whose part of a collective write failed waits for the other ranks to
#: reach the agreement [s]; past it they are taken to be stuck inside the call.
WAIT_S = 30.0
#: Bytes of a rank's error text carried by the agreement (a longer one is cut).
MESSAGE_BYTES = 1024
#: Polling interval of the wait [s]: a blocking MPI wait would also hold off Python's signal
#: handlers (parallel_gut/io/signals.py) for as long as it lasts.
POLL_S = 0.001


class WriteAgreement:
    """Whether a collective write succeeded on every rank (see the module docstring). Built
    collectively (it duplicates ``comm``)."""

    def __init__(self, comm):
        self.comm = comm.Dup()

    def errors(self, error: str | None) -> list[str] | None:
        """Every rank's error text in rank order ('' where its part succeeded), given this
        rank's ``error`` (None: its part succeeded); collective. None when this rank's part
        failed and the others did not come within :data:`WAIT_S`."""
        size = self.comm.size
        if size == 1:
            return [error or ""]
        mine = np.zeros(MESSAGE_BYTES, dtype=np.uint8)
        if error:
            text = error.encode("utf-8", "replace")[:MESSAGE_BYTES - 1] or b"?"
            mine[:len(text)] = np.frombuffer(text, dtype=np.uint8)
        every = np.zeros((size, MESSAGE_BYTES), dtype=np.uint8)
        request = self.comm.Iallgather(mine, every)
        deadline = time.monotonic() + WAIT_S
        while not request.Test():
            if error and time.monotonic() > deadline:
                return None          # the request stays posted: this rank is leaving
            time.sleep(POLL_S)
        return [bytes(row).split(b"\0", 1)[0].decode("utf-8", "replace") for row in every]

    def free(self) -> None:
        """Release the communicator (after the last agreement, when every rank succeeded)."""
        self.comm.Free()
