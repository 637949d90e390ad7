"""Fidelity harness: recorded flights of the real firmware (tests/data/reference/) against the same script flown on
the SITL, figure by figure (docs/fidelity.md)."""
