"""The rotor and stator structure: Timoshenko finite elements, lumped bodies, modal reduction."""
