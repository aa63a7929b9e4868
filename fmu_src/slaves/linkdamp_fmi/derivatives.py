"""fmi2GetRealOutputDerivatives' request, checked for a slave (DcMotor, ElasticLinkage): the outputs and
orders asked for, or SlaveError naming what cannot be given."""
from .base import SlaveError


def requested_output_derivatives(slave, vrs, orders, allowed, without=None) -> list:
    """[(output name, order)] of fmi2GetRealOutputDerivatives(vrs, orders) for `slave` (a TableSlave) that gives
    the orders `allowed` (a tuple, maxOutputDerivativeOrder its largest). SlaveError before
    fmi2ExitInitializationMode, for a length mismatch, a valueReference that is no output, an output in
    `without` ({name: why it has no derivative}), or an order not allowed."""
    if slave._mode not in ("step", "terminated") or slave._model is None:
        raise SlaveError(f"fmi2GetRealOutputDerivatives in {slave._mode} mode: allowed after "
                         f"fmi2ExitInitializationMode")
    if len(vrs) != len(orders):
        raise SlaveError(f"{len(vrs)} valueReferences, {len(orders)} orders")
    out = []
    for vr, order in zip(vrs, orders):
        v = slave._by_vr.get(vr)
        if v is None or v.causality != "output":
            name = f"{v.causality} {v.name}" if v is not None else "no variable"
            given = ", ".join(o.name for o in slave.table.outputs if o.name not in (without or {}))
            raise SlaveError(f"valueReference {vr} ({name}) is no output: fmi2GetRealOutputDerivatives "
                             f"gives the derivatives of {given}")
        if without and v.name in without:
            raise SlaveError(f"output {v.name} has no time derivative: {without[v.name]}")
        if isinstance(order, bool) or order not in allowed:
            raise SlaveError(f"output {v.name}: derivative order must be in {list(allowed)} "
                             f"(maxOutputDerivativeOrder = {max(allowed)}), got {order!r}")
        out.append((v.name, order))
    return out
