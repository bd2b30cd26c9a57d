"""The report's tables as pandas DataFrames, written by pandas' own writers: Markdown
(``DataFrame.to_markdown``, through tabulate), LaTeX (``DataFrame.to_latex``, booktabs)
and CSV (``DataFrame.to_csv``).

A report module computes its rows (:mod:`rampbench.report.statistics`,
:mod:`rampbench.report.paired`, ...), formats each cell as the text a reader sees, and
hands the columns and rows here; the same frame can be written in any of the formats.
"""

from __future__ import annotations

import pandas as pd


def table(columns: list[str], rows: list[list[str]]) -> pd.DataFrame:
    """A table of formatted cells (every cell a string, as the reader sees it)."""
    return pd.DataFrame(rows, columns=columns, dtype=object)


def markdown(frame: pd.DataFrame) -> list[str]:
    """A GitHub-flavoured Markdown table, one line per element; cells as given (no
    number parsing: the formatting is the report's)."""
    text = frame.to_markdown(index=False, tablefmt="github", disable_numparse=True)
    return text.splitlines()


def latex(frame: pd.DataFrame, column_format: str) -> list[str]:
    """A booktabs ``tabular`` (``\\usepackage{booktabs}``), cells as given: they are
    already LaTeX."""
    text = frame.to_latex(index=False, escape=False, column_format=column_format)
    return text.rstrip("\n").splitlines()


def csv_text(frame: pd.DataFrame) -> str:
    """CSV with a header, floats to four decimals, NaN as an empty field."""
    return frame.to_csv(index=False, float_format="%.4f", na_rep="", lineterminator="\n")
