"""The data engine: interaction programs, IK contacts, scenes, rendering, detector noise,
and the BEHAVE sequence layout (see engine.py for the flow)."""
