"""Runtime: fixed-rate scheduler, real-time set-up, daemon lifecycle, sd_notify, control socket.

``irb6_hil.config`` is imported first on purpose: its package imports every section (this one's
``runtime.config`` included), so importing ``irb6_hil.runtime.config`` before it would otherwise
meet a half-initialised module.
"""

import irb6_hil.config  # noqa: F401  (import order, see above)
