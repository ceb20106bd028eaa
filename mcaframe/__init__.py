"""mcaframe: movable cellular automata (2D DEM) for deformation, fracture and adhesive wear.

Data flows one way: recipe -> scene -> model (laws) -> integrator -> recorders -> replay/analysis.
"""
__version__ = "0.1.0"
