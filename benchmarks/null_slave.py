"""A pythonfmu slave that does nothing: two Real inputs, three Real outputs, do_step returns at once.

Built by benchmarks/bench_cosim.py to measure the fixed cost of the FMI boundary (fmpy ->
pythonfmu binary -> Python and back) that every co-simulation macro step pays on top of the
physics, whatever the model.
"""
from pythonfmu import Fmi2Causality, Fmi2Initial, Fmi2Slave, Real


class NullSlave(Fmi2Slave):
    """No physics: the cost of a macro step over it is the FMI boundary alone."""

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.u1 = self.u2 = 0.0
        self.y1 = self.y2 = self.y3 = 0.0
        for name in ("u1", "u2"):
            self.register_variable(Real(name, causality=Fmi2Causality.input))
        for name in ("y1", "y2", "y3"):
            self.register_variable(Real(name, causality=Fmi2Causality.output,
                                        initial=Fmi2Initial.exact))

    def do_step(self, current_time, step_size):
        return True
