"""How the diagrams' stages are wired and logged: the pieces the rig, the controller stack
and the closed loop share.

* :class:`OutputRouter` connects the outputs of stages that hold all their outputs in one
  :data:`~stewart_drake.framework.sampled.BLOCK` vector through one C++ ``Selector``, so a
  stage costs one Python call per sample for all its readers (docs/performance.md).
* :data:`LOGGED` names every logged signal and the stage that outputs it; a diagram
  exports the ports its signals come from (:func:`export_log_sources`) and the diagram that
  holds the logger reads them back (:func:`log_ports`).
"""

from dataclasses import dataclass

from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import LogVectorOutput, Multiplexer, Selector, SelectorParams

from stewart_drake.framework.sampled import BLOCK

#: Logged signals: name -> (the part that outputs it, its output port name; None: the
#: port a diagram names itself, see :func:`export_log_sources`).
LOGGED = {
    "reference": ("command", "reference"),
    "pose": ("truth", "task_pose"),
    "velocity": ("truth", "task_velocity"),
    "leg_lengths": ("truth", "leg_lengths"),
    "closure_gap": ("truth", "closure_gap"),
    "measured_lengths": ("sensor", "measured_lengths"),
    # what the estimator reads: EncoderFaults' output, the sensor's without encoder faults
    "encoder_readings": ("readings", None),
    "gyro": ("gyro", "angular_velocity"),
    "lengths_hat": ("estimator", "lengths_hat"),
    "length_rates_hat": ("estimator", "length_rates_hat"),
    "q_hat": ("estimator", "q_hat"),
    "qdot_hat": ("estimator", "qdot_hat"),
    "qddot_hat": ("estimator", "qddot_hat"),
    "fk_status": ("estimator", "fk_status"),
    "force": ("controller", "force"),
    "saturated": ("controller", "saturated"),
    "sliding_variable": ("controller", "sliding_variable"),
    "w2_norm": ("controller", "w2_norm"),
    "supervisor_status": ("supervisor", "status"),  # [state, fault code, leg, time]
    "force_residual": ("supervisor", "force_residual"),  # N, sent - delivered (estimated)
    # what reaches the plant: the actuators' output, the force path's end without them
    "applied_force": ("applied", None),
}


def has_block(system) -> bool:
    """Whether ``system`` holds all its outputs in one :data:`.sampled.BLOCK` vector."""
    return system.HasOutputPort(BLOCK) and hasattr(system, "output_slice")


@dataclass(frozen=True)
class LogSource:
    """Where a logged signal is read in a built diagram: its output port ``port`` (an
    exported port of the diagram), columns ``start:stop`` of it."""

    port: str
    start: int
    stop: int


def export_log_sources(
    builder: DiagramBuilder, parts: dict, named: dict, signals=None
) -> dict[str, LogSource]:
    """Export the output ports that the logged ``signals`` (default: those of
    :data:`LOGGED` whose part is in ``parts`` or ``named``) are read from, once each, as
    ``<system>.<port>``; returns each signal's :class:`LogSource`.

    A signal of a part with a :data:`.sampled.BLOCK` output (the estimator, the paper's
    controllers, the supervisor, the truth) is a slice of that one vector: the logger then
    costs one Python call per stage and sample instead of one per signal. ``named``: the
    (system, output name) of the ``(part, None)`` entries of :data:`LOGGED`, or of a part
    whose output has another name in this diagram.
    """
    signals = (
        [s for s, (part, _) in LOGGED.items() if part in parts or part in named]
        if signals is None
        else signals
    )
    exported, sources = {}, {}
    for signal in signals:
        part, port = LOGGED[signal]
        system, port = named[part] if part in named else (parts[part], port)
        if has_block(system):
            source, (start, stop) = system.GetOutputPort(BLOCK), system.output_slice(port)
        else:
            source = system.GetOutputPort(port)
            start, stop = 0, source.size()
        name = f"{system.get_name()}.{source.get_name()}"
        if name not in exported:
            exported[name] = builder.ExportOutput(source, name)
        sources[signal] = LogSource(name, start, stop)
    return sources


def log_ports(diagrams_and_sources, signals=None) -> tuple[list, dict]:
    """The output ports a logger reads, once each, and each signal's columns in the log.
    ``diagrams_and_sources``: (diagram, its :func:`export_log_sources` result) pairs, or
    (None, {signal: (output port, start, stop)}) for ports of the logger's own diagram;
    ``signals``: their order in the log (default :data:`LOGGED`'s)."""
    where = {}
    for diagram, sources in diagrams_and_sources:
        for signal, source in sources.items():
            if diagram is None:
                port, start, stop = source
            else:
                port = diagram.GetOutputPort(source.port)
                start, stop = source.start, source.stop
            where.setdefault(signal, (port, start, stop))
    ports, columns, offsets = [], {}, {}
    column = 0
    for signal in LOGGED if signals is None else signals:
        if signal not in where:
            continue
        port, start, stop = where[signal]
        key = (port.get_system().get_name(), port.get_index())
        if key not in offsets:
            offsets[key] = column
            ports.append(port)
            column += port.size()
        columns[signal] = (offsets[key] + start, offsets[key] + stop)
    return ports, columns


class OutputRouter:
    """Connects outputs of the stages to their readers, at :meth:`build`.

    An output of a stage with a :data:`.sampled.BLOCK` vector is taken from that vector by
    one C++ ``Selector`` (``stage_outputs``, an output port per routed output, named
    ``<stage>.<output>``): the stage then costs one Python call per sample for all its
    readers and the logger together, instead of one per port. The Selector's
    outputs depend only on their own block, so the stages' caches stay valid between
    samples (a ``Demultiplexer``'s outputs depend on time: every integrator step would
    recompute the chain). The stage's own named ports give the same values (tested).
    Any other output is connected directly. ``export``: the outputs to export from the
    diagram instead of (or as well as) connecting them, by the exported port's name.
    """

    def __init__(self, builder: DiagramBuilder):
        self._builder = builder
        self._wanted = []  # (system, output name, input port or exported port name)

    def connect(self, system, name: str, destination) -> None:
        self._wanted.append((system, name, destination))

    def export(self, system, name: str, exported_name: str) -> None:
        """Export ``system``'s output ``name`` from the diagram as ``exported_name``."""
        self._wanted.append((system, name, exported_name))

    def _attach(self, port, destination) -> None:
        if isinstance(destination, str):
            self._builder.ExportOutput(port, destination)
        else:
            self._builder.Connect(port, destination)

    def build(self):
        """Make the connections; returns the Selector (None when nothing is routed)."""
        routed = [wanted for wanted in self._wanted if has_block(wanted[0])]
        for system, name, destination in self._wanted:
            if not has_block(system):
                self._attach(system.GetOutputPort(name), destination)
        if not routed:
            return None
        blocks = list(dict.fromkeys(system for system, _, _ in routed))
        outputs = list(dict.fromkeys((system, name) for system, name, _ in routed))
        params = SelectorParams()
        params.inputs = [
            SelectorParams.InputPortParams(
                name=system.get_name(), size=system.GetOutputPort(BLOCK).size()
            )
            for system in blocks
        ]
        params.outputs = [
            SelectorParams.OutputPortParams(
                name=f"{system.get_name()}.{name}",
                selections=[
                    SelectorParams.OutputSelection(
                        input_port_index=blocks.index(system), input_offset=k
                    )
                    for k in range(*system.output_slice(name))
                ],
            )
            for system, name in outputs
        ]
        selector = self._builder.AddNamedSystem("stage_outputs", Selector(params))
        for i, system in enumerate(blocks):
            self._builder.Connect(system.GetOutputPort(BLOCK), selector.get_input_port(i))
        for system, name, destination in routed:
            self._attach(selector.get_output_port(outputs.index((system, name))), destination)
        return selector


def aligned_logs(log, columns: dict, *, continuous_parts=("truth",), sample_offset=0.0) -> dict:
    """The logged signals of ``log`` (a ``VectorLog``; ``columns``: signal -> (start,
    stop), :func:`log_ports`) as arrays (samples x size), plus ``time``, aligned so that
    row k is the value in effect at ``time[k]``.

    Drake publishes a time's loggers before its discrete updates, so a sampled stage's
    log at t_k holds what it output during [t_{k-1}, t_k); those signals are moved one
    row earlier, and the last row, whose successor was never logged, is dropped from
    every signal. (This holds because logging.period divides the sample period.) The
    signals of ``continuous_parts`` (the plant's truth) are exact at their time. With a
    discrete plant the stages sample ahead of the grid (``sample_offset`` > 0) and the
    logger at t_k already sees what they committed for t_k: no shift.
    """
    data = log.data().T
    rows = max(len(data) - 1, 1)
    out = {"time": log.sample_times()[:rows].copy()}
    shift = sample_offset == 0.0
    for name, (part, _) in LOGGED.items():
        if name not in columns:
            continue
        start, stop = columns[name]
        signal = data[:, start:stop]
        held = part not in continuous_parts
        out[name] = (
            signal[1 : rows + 1] if shift and held and len(data) > 1 else signal[:rows]
        ).copy()
    return out


def add_logger(builder: DiagramBuilder, diagrams_and_sources, period: float):
    """One ``LogVectorOutput`` logger, named ``logger``, for every signal of
    ``diagrams_and_sources`` (:func:`log_ports`), a ``Multiplexer`` in front: every extra
    logger would cost the simulator per integrator step, not per sample. Returns (the
    logger, each signal's columns in its log)."""
    ports, columns = log_ports(diagrams_and_sources)
    mux = builder.AddNamedSystem("log_mux", Multiplexer([p.size() for p in ports]))
    for i, port in enumerate(ports):
        builder.Connect(port, mux.get_input_port(i))
    logger = LogVectorOutput(mux.get_output_port(0), builder, period)
    logger.set_name("logger")
    return logger, columns
