"""Runtime: fixed-rate scheduler, real-time set-up, daemon lifecycle, sd_notify, control socket,
the data-path cycle and the offline stepper.

Import what you need from its module (``irb6_hil.runtime.daemon``, ``.cycle``, ``.config``, ...):
the package itself imports nothing, so that reading the runtime section (``runtime.config``)
does not load the daemon, the sockets and numpy with it.
"""
