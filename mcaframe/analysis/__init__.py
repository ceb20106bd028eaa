"""Analysis of snapshots: wear (fragments, transferred material) and the wear-regime label."""
from mcaframe.analysis.regime import (DEFAULTS, REGIMES, RULES, SUBLABELS, classify_quantities,
                                      classify_regime, regime_quantities, rule_floor)
from mcaframe.analysis.wear import (BodyWear, Fragment, WearReport, analyze_snapshot, analyze_wear,
                                    bonded_components, connected_components,
                                    count_bonds_per_body, hexagonal_element_area)

__all__ = [
    "BodyWear", "Fragment", "WearReport", "analyze_snapshot", "analyze_wear",
    "bonded_components", "connected_components", "count_bonds_per_body",
    "hexagonal_element_area", "classify_regime", "classify_quantities", "regime_quantities",
    "rule_floor", "REGIMES", "SUBLABELS", "RULES", "DEFAULTS",
]
