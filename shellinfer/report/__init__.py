"""Figures and the self-contained HTML report of a posterior (matplotlib imported lazily).

``render_report`` / ``write_report`` build the page; ``method_paragraph`` the paragraph to paste;
:mod:`.numbers` rounds values to their uncertainty; :mod:`.predictive` summarises the replicated W.
"""

from .html import CITATION, caveats, method_paragraph, render_report, write_report
from .numbers import estimate, format_number, round_by_width
from .predictive import folds_check

__all__ = ["CITATION", "caveats", "estimate", "folds_check", "format_number", "method_paragraph", "render_report",
           "round_by_width", "write_report"]
