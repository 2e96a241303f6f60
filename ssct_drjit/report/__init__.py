"""The `report` stage: a sweep's answers as Markdown tables (`tables`), its matplotlib plots and the
run page's heat maps (`plots`), and the self-contained HTML pages of `ssct report` and `ssct run`
(`pages`).
"""
from .pages import (HIGHER_BETTER, LOWER_BETTER, budget_section, layers_html, methods_html, scene_page,
                    summary_table, sweep_report)
from .plots import budget_ratio_plot, error_vs_roughness, write_colorbar, write_heatmap
from .tables import (BUDGET_PARTS, budget_answer_md, content_answer_md, filter_answer_md, layers_answer_md, methods_answer_md,
                     swept_keys, winners)

__all__ = ["HIGHER_BETTER", "LOWER_BETTER", "budget_section", "layers_html", "methods_html", "scene_page",
           "summary_table", "sweep_report", "budget_ratio_plot", "error_vs_roughness", "write_colorbar",
           "write_heatmap", "BUDGET_PARTS", "budget_answer_md", "content_answer_md", "filter_answer_md", "layers_answer_md",
           "methods_answer_md", "swept_keys", "winners"]
