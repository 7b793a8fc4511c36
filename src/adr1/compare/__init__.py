"""``adr1 compare``: two result files (``pdm.json`` or ``rfb.json``) as a paired difference with its interval.

"A beats B" is a statement about the same scenarios or clips: the mean paired difference A − B
over the items both files scored, with a 95 % bootstrap interval resampled by log. An interval
that holds 0 is reported as noise, not as a result.
"""

from adr1.compare.files import compare_files, format_comparison, verdict

__all__ = ["compare_files", "format_comparison", "verdict"]
