"""What Drake's framework charges per system at 1 kHz, with the caches hot: the floor under every
Python LeafSystem of the loop.

Each figure is the extra wall time per 1 ms step of a Simulator when ten copies of one kind of
system are added to a diagram of one C++ ZeroOrderHold, divided by ten:

- ``zoh_us``: a C++ ZeroOrderHold (a periodic discrete update, in C++);
- ``python_update_empty_us``: a Python LeafSystem with a periodic discrete update that does nothing
  (Drake's call into Python and back);
- ``python_update_writing_us``: the same, writing one entry of its state through
  ``get_mutable_value`` (how the loop's systems update);
- ``zoh_python_output_zoh_us``: a C++ hold, a Python output port that copies its input (``Eval``,
  ``SetFromVector``) and a C++ hold sampling it: a Python calculation between two C++ systems.

Prints one JSON object with each figure (µs, median of ``--rounds`` rounds).

    python benchmarks/framework_costs.py [--rounds 3]
"""

import argparse
import json
import time

import numpy as np
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder, LeafSystem
from pydrake.systems.primitives import ConstantVectorSource, ZeroOrderHold


class _Update(LeafSystem):
    def __init__(self, write: bool):
        super().__init__()
        self._write = write
        self.DeclareDiscreteState(7)
        self.DeclarePeriodicDiscreteUpdateEvent(1e-3, 0.0, self._update)

    def _update(self, context, discrete_state):
        if self._write:
            discrete_state.get_mutable_value(0)[0] += 1.0


class _Copy(LeafSystem):
    def __init__(self):
        super().__init__()
        self.DeclareVectorInputPort("u", 7)
        self.DeclareVectorOutputPort("y", 7, self._calc)

    def _calc(self, context, output):
        output.SetFromVector(self.get_input_port().Eval(context))


def _step_us(kind: str, copies: int, steps: int = 2000) -> float:
    builder = DiagramBuilder()
    for _ in range(copies):
        if kind == "zoh":
            source = builder.AddSystem(ConstantVectorSource(np.zeros(7)))
            hold = builder.AddSystem(ZeroOrderHold(1e-3, 7))
            builder.Connect(source.get_output_port(), hold.get_input_port())
        elif kind in ("empty", "writing"):
            builder.AddSystem(_Update(kind == "writing"))
        else:
            first, copy, second = (builder.AddSystem(ZeroOrderHold(1e-3, 7)), builder.AddSystem(_Copy()),
                                   builder.AddSystem(ZeroOrderHold(1e-3, 7)))
            builder.Connect(first.get_output_port(), copy.get_input_port())
            builder.Connect(copy.get_output_port(), second.get_input_port())
            builder.Connect(second.get_output_port(), first.get_input_port())
    simulator = Simulator(builder.Build())
    simulator.Initialize()
    simulator.AdvanceTo(0.2)
    start = time.perf_counter()
    simulator.AdvanceTo(0.2 + steps * 1e-3)
    return (time.perf_counter() - start) / steps * 1e6


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--rounds", type=int, default=3)
    args = parser.parse_args()
    figures = {"zoh_us": [], "python_update_empty_us": [], "python_update_writing_us": [],
               "zoh_python_output_zoh_us": []}
    for _ in range(args.rounds):
        base = _step_us("zoh", 1)
        for name, kind, copies in (("zoh_us", "zoh", 11), ("python_update_empty_us", "empty", 10),
                                   ("python_update_writing_us", "writing", 10),
                                   ("zoh_python_output_zoh_us", "chain", 10)):
            # The base diagram has one hold; ten more holds make eleven.
            figures[name].append((_step_us(kind, copies) - base) / 10)
    print(json.dumps({"benchmark": "framework_costs", "rounds": args.rounds,
                      **{k: round(float(np.median(v)), 2) for k, v in figures.items()}}, indent=2))


if __name__ == "__main__":
    main()
