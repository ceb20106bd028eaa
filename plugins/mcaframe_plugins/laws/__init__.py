"""The bundled laws, one module per family: ``elasticity``, ``plasticity``, ``fracture``,
``adhesion``, ``friction``.  Each module registers its laws through its family's hook."""
