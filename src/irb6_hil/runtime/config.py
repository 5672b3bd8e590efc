"""Runtime section of the configuration: loop rate, real-time set-up, overruns, control socket."""

from __future__ import annotations

import re
from typing import Any, Literal

from pydantic import Field, field_validator, model_validator

from irb6_hil.config.base import Section

_OCTAL_MODE = re.compile(r"^0?o?([0-7]{3,4})$")


class RealtimeConfig(Section):
    """Real-time set-up of the loop thread. A step the OS refuses is warned about and skipped."""

    sched_fifo: bool = Field(default=True, description="run the loop thread under SCHED_FIFO")
    priority: int = Field(default=80, ge=1, le=99, description="SCHED_FIFO priority (1..99)")
    cpu_affinity: tuple[int, ...] = Field(
        default=(), description="CPUs the loop thread may run on; empty = leave as inherited"
    )
    mlockall: bool = Field(
        default=True, description="lock all current and future memory (no paging)"
    )
    mlock_on_fault: bool = Field(
        default=False,
        description="MCL_ONFAULT: lock pages when first touched, not by populating every mapping",
    )
    gc_freeze: bool = Field(
        default=True,
        description="after start-up: collect, gc.freeze() and gc.disable(); collect young objects "
        "only in slack time",
    )
    gc_min_slack_fraction: float = Field(
        default=0.5,
        gt=0.0,
        le=1.0,
        description="collect garbage only when at least this fraction of the period is left",
    )
    heap_trim_interval_s: float = Field(
        default=10.0,
        ge=0.0,
        le=3600.0,
        description="return the C heap's free pages to the OS this often (glibc malloc_trim, "
        "in the process that writes the log: the control plane's, or with control_plane 'thread' "
        "the daemon's main thread; without it the writer's malloc arena creeps up); 0 = never",
    )
    gil_switch_interval_s: float = Field(
        default=0.0005,
        gt=0.0,
        le=0.1,
        description="sys.setswitchinterval: bounds how long another Python thread can hold the "
        "GIL after the loop thread wakes (CPython default 0.005 s)",
    )

    @field_validator("cpu_affinity")
    @classmethod
    def _cpus_valid(cls, value: tuple[int, ...]) -> tuple[int, ...]:
        if any(cpu < 0 for cpu in value):
            raise ValueError("CPU numbers must be >= 0")
        if len(set(value)) != len(value):
            raise ValueError("CPU numbers must not repeat")
        return value


class OverrunConfig(Section):
    """How deadline misses are judged. The daemon only counts and reports them (SlotInfo.overrun,
    SlotInfo.skipped); the safety layer reads these thresholds and decides on a trip."""

    max_consecutive: int = Field(
        default=3,
        ge=1,
        le=1000,
        description="consecutive overrun slots after which the safety layer trips and the "
        "watchdog is no longer fed",
    )
    max_skipped_slots: int = Field(
        default=12,
        ge=1,
        le=100000,
        description="whole slots skipped by one overrun after which the safety layer trips "
        "(12 at 120 Hz = 100 ms without a command)",
    )
    log_interval_s: float = Field(
        default=1.0, gt=0.0, le=60.0, description="at most one overrun log line per interval"
    )


class ControlSocketConfig(Section):
    """The Unix control socket (no network listener exists)."""

    max_request_bytes: int = Field(
        default=65536, ge=256, le=16 * 1024 * 1024, description="longest accepted request line"
    )
    reply_timeout_s: float = Field(
        default=2.0, gt=0.0, le=60.0, description="how long a command waits for the loop thread"
    )
    idle_timeout_s: float = Field(
        default=10.0, gt=0.0, le=3600.0, description="close a connection silent for this long"
    )
    request_timeout_s: float = Field(
        default=2.0,
        gt=0.0,
        le=60.0,
        description="close a connection whose request line is not complete, or whose replies "
        "are not read, within this long (a slow client)",
    )
    max_clients: int = Field(default=8, ge=1, le=256, description="concurrent connections")
    reserved_clients: int = Field(
        default=2,
        ge=1,
        le=64,
        description="connections past max_clients that are still accepted, answering only "
        "status and stop; past those the oldest idle connection is closed for a new one",
    )
    max_requests_per_s: float = Field(
        default=50.0,
        gt=0.0,
        le=10000.0,
        description="requests read per second and connection; more wait (backpressure)",
    )
    max_total_requests_per_s: float = Field(
        default=200.0,
        gt=0.0,
        le=100000.0,
        description="requests and new connections per second over all connections; more wait, "
        "so that a flood cannot keep the socket thread (which shares the loop's interpreter "
        "lock) busy",
    )
    sched_fifo_priority: int = Field(
        default=1,
        ge=0,
        le=98,
        description="SCHED_FIFO priority of the socket thread, below the loop's; 0 = ordinary "
        "scheduling. Above ordinary processes it is never preempted while it holds the "
        "interpreter lock the loop needs",
    )
    request_burst: int = Field(
        default=20, ge=1, le=10000, description="requests a connection may send at once"
    )
    max_reply_backlog_bytes: int = Field(
        default=1 << 20,
        ge=4096,
        le=64 * 1024 * 1024,
        description="unread reply bytes per connection; past it no more requests are read",
    )
    motion_groups: tuple[str, ...] = Field(
        default=(),
        description="groups (names or gids) allowed to send start, reset, recover and tare; "
        "empty: everyone who can open the socket; status and stop are always open",
    )
    max_queued_commands: int = Field(
        default=16, ge=1, le=1024, description="commands waiting for the loop; more are refused"
    )
    commands_per_cycle: int = Field(
        default=2, ge=1, le=64, description="commands the loop applies between two cycles at most"
    )


class RuntimeConfig(Section):
    """Loop rate, real-time set-up, overrun policy, watchdog, control socket."""

    rate_hz: float = Field(default=120.0, gt=0.0, le=10000.0, description="control loop rate")
    realtime: RealtimeConfig = RealtimeConfig()
    overrun: OverrunConfig = OverrunConfig()
    watchdog: bool = Field(
        default=True,
        description="feed the systemd watchdog (WATCHDOG=1) when the unit sets WatchdogSec",
    )
    stop_timeout_s: float = Field(
        default=3.0,
        gt=0.0,
        le=60.0,
        description="after a stop request, close anyway (and exit 1) if the cycle has not "
        "stopped by then",
    )
    socket_path: str = Field(
        default="/run/irb6-hil/control.sock", min_length=1, description="control socket path"
    )
    socket_mode: int = Field(
        default=0o660,
        description="file mode of the control socket; octal string ('0660') or int; "
        "never writable by others",
    )
    control_socket: ControlSocketConfig = ControlSocketConfig()
    lock_directory: str = Field(
        default="/run/irb6-hil",
        min_length=1,
        description="where the locks on the hardware a daemon drives live (CAN bus, JR3); every "
        "daemon of the machine must use the same one. A simulated setup locks its record "
        "directory instead (runtime.instance_lock)",
    )
    on_control_plane_loss: Literal["stop", "continue"] = Field(
        default="stop",
        description="when the control plane (the control socket, and with control_plane "
        "'process' the log writer) has died or stopped answering: 'stop' = a category 2 stop; "
        "'continue' = keep running; either way the systemd watchdog is not fed until a new "
        "control plane serves",
    )
    control_plane: Literal["process", "thread"] = Field(
        default="process",
        description="where the control socket, task checking and the log writer run: 'process' "
        "= a process of their own, so nothing they do can hold the loop's interpreter lock; "
        "'thread' = threads of the loop's process (embedding, tests)",
    )
    control_plane_timeout_s: float = Field(
        default=5.0,
        gt=0.0,
        le=60.0,
        description="with control_plane 'process': a control-plane process silent this long "
        "(it sends a heartbeat every 0.1 s) is lost: killed, replaced, and reacted to per "
        "on_control_plane_loss",
    )

    @model_validator(mode="after")
    def _socket_below_loop(self) -> RuntimeConfig:
        socket_priority = self.control_socket.sched_fifo_priority
        if socket_priority and socket_priority >= self.realtime.priority:
            raise ValueError(
                f"control_socket.sched_fifo_priority {socket_priority} must be below "
                f"realtime.priority {self.realtime.priority}: the socket must not preempt the loop"
            )
        return self

    @field_validator("socket_mode", mode="before")
    @classmethod
    def _parse_mode(cls, value: Any) -> Any:
        if isinstance(value, str):
            match = _OCTAL_MODE.match(value.strip())
            if match is None:
                raise ValueError(f"socket_mode {value!r} is not an octal mode like '0660'")
            return int(match.group(1), 8)
        return value

    @field_validator("socket_mode")
    @classmethod
    def _mode_safe(cls, value: int) -> int:
        if not 0 <= value <= 0o777:
            raise ValueError(f"socket_mode {value:#o} is outside 0000..0777")
        if value & 0o002:
            raise ValueError(
                f"socket_mode {value:#o} lets any local user command the robot (others-writable)"
            )
        if not value & 0o200:
            raise ValueError(f"socket_mode {value:#o} does not let the owner write")
        return value

    @field_validator("socket_path")
    @classmethod
    def _path_fits(cls, value: str) -> str:
        # sun_path holds 108 bytes including the terminating NUL
        if len(value.encode()) > 107:
            raise ValueError("socket_path is longer than the 107 bytes a Unix socket path allows")
        return value

    @property
    def period_ns(self) -> int:
        """The nominal period in integer nanoseconds."""
        return round(1e9 / self.rate_hz)
