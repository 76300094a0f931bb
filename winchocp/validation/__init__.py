"""First-principles checks of the models, independent of their DAEs.

:func:`chain_run` runs case 2 (``ex2``) as a discrete chain of point masses, lifted from
the ground one by one with momentum-conserving inelastic jerks and laid down one by one
(stopped by the ground with no impulse on the chain), exact between its events; as the
number of links grows it converges to case 2 with ``flux = pickup`` (``docs/model.md``,
"Where the paper's equations break first principles").  Used by the tests; it imports
the models, and nothing but the interfaces and the tests import it.
"""
from __future__ import annotations

from .chain import ChainRun, chain_run

__all__ = ["ChainRun", "chain_run"]
