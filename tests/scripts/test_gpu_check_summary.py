"""scripts/gpu_check_summary.py: what a GPU check left, as Markdown; what it did not leave reads 'not measured'."""

import json

from tests.recipes.recipe_helpers import load_script

summary = load_script("gpu_check_summary")


def test_an_empty_folder_is_not_measured_everywhere(tmp_path):
    text = summary.summarize(tmp_path)
    assert "## The box benchmark" in text
    assert text.count("not measured") >= 4


def test_the_box_benchmark_is_reported_from_the_evaluation(tmp_path):
    (tmp_path / "eval").mkdir()
    result = {"summary": {"trials": 20, "successes": 7, "interval": [0.18, 0.57], "reached_top_fraction": 0.4,
                          "fall_fraction": 0.1}}
    (tmp_path / "eval" / "evaluation.json").write_text(json.dumps({"box": {"results": {"policy": result}}}))
    assert "| policy | 20 | 7/20 (18%-57%) | 40% | 10% |" in summary.summarize(tmp_path)
