"""The truss plant: model core, hardware adapters, the plant and driver nodes, the check."""
