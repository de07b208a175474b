"""A control-law plugin whose module raises at import (a missing dependency, a bug)."""

raise RuntimeError('broken_law needs a module this machine lacks (raised on purpose)')
