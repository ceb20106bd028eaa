"""Analysis of snapshots: wear (fragments, transferred material) and the wear-regime label."""
from mcaframe.analysis.regime import REGIMES, SUBLABELS, classify_regime
from mcaframe.analysis.wear import (BodyWear, Fragment, WearReport, analyze_snapshot, analyze_wear,
                                    bonded_components, connected_components,
                                    count_bonds_per_body, hexagonal_element_area)

__all__ = [
    "BodyWear", "Fragment", "WearReport", "analyze_snapshot", "analyze_wear",
    "bonded_components", "connected_components", "count_bonds_per_body",
    "hexagonal_element_area", "classify_regime", "REGIMES", "SUBLABELS",
]
