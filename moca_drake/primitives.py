"""Small Drake systems the loop is wired with."""

import numpy as np
from pydrake.systems.framework import BasicVector, LeafSystem, NumericParameterIndex


class ConstantVector(LeafSystem):
    """A constant vector output (``y0``), held as a numeric parameter.

    Unlike Drake's ConstantVectorSource, whose output is declared to depend on all sources (time
    included), this output depends on the parameter alone: Drake computes it once per context and
    serves the cached value, so the cache entries that read it downstream stay valid from step to
    step (the impedance controllers' ``references``, CartesianImpedanceBase, are recomputed only
    when a reference changes, not at every 1 ms tick).

    .. pydrake_system::

        name: ConstantVector
        output_ports:
        - y0
    """

    def __init__(self, value):
        super().__init__()
        value = np.array(value, dtype=float).reshape(-1)
        self._index = self.DeclareNumericParameter(BasicVector(value))
        self.DeclareVectorOutputPort("y0", value.size, self._calc, {self.numeric_parameter_ticket(NumericParameterIndex(self._index))})

    def _calc(self, context, output):
        output.SetFromVector(context.get_numeric_parameter(self._index).value())
