"""The RL baselines' bookkeeping: merging two curves files, and the --condition syntax."""

import json

import pytest

from uvms_gym.errors import UserInputError
from uvms_gym.train.baselines import merge_curves, parse_condition


def test_merge_keeps_both_runs_with_their_eval_settings_and_the_second_ship(tmp_path):
    def doc(n_demos, freq, episodes, best):
        run = {"algo": "ppo", "seed": 0, "from_scratch": n_demos == 0, "demos": n_demos, "curve": []}
        return {
            "runs": [run],
            "conditions": [[n_demos, None, 10]],
            "eval": {"freq_env_steps": freq, "episodes": episodes, "seeds_from": "10_000 + seed"},
            "meta": {"command": f"c{n_demos}", "wall_time_s": 10.0},
            "best": {"run": best},
        }

    (tmp_path / "a.json").write_text(json.dumps(doc(0, 25000, 20, "scratch")))
    (tmp_path / "b.json").write_text(json.dumps(doc(20, 10000, 10, "demos")))
    m = merge_curves(tmp_path / "a.json", tmp_path / "b.json", tmp_path / "m.json")
    assert [(r["demos"], r["eval_freq"], r["eval_episodes"]) for r in m["runs"]] == [(0, 25000, 20), (20, 10000, 10)]
    assert m["best"]["run"] == "demos" and m["best_of_first"]["run"] == "scratch"
    assert m["meta"]["wall_time_s"] == 20.0 and len(m["meta"]["made_by"]) == 2
    assert json.loads((tmp_path / "m.json").read_text()) == m


@pytest.mark.parametrize(
    ("text", "want"),
    [
        ("0", (0, None, None)),
        ("20:", (20, None, None)),
        ("20:a.yml", (20, "a.yml", None)),
        ("5:b.yml:300", (5, "b.yml", 300)),
    ],
)
def test_a_condition_is_demos_then_an_optional_yaml_and_steps(text, want):
    assert parse_condition(text) == want


@pytest.mark.parametrize("text", ["", "x", "1:a:b", "1:a:2:3", "-1"])
def test_a_bad_condition_is_one_user_input_error(text):
    with pytest.raises(UserInputError, match=r"^--condition: expected DEMOS\[:YAML\[:STEPS\]\]"):
        parse_condition(text)
