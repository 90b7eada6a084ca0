"""The answer format recorded beside a fine-tuned model (dbfly_answer.json) and the refusal to decode it otherwise."""
import json

import pytest

from dbfly.model.answer_format import (ANSWER_FORMAT_FILE, AnswerFormatError, check_answer_format, read_answer_format,
                                       write_answer_format)


def test_a_recorded_format_is_read_back_and_a_missing_one_is_none(tmp_path):
    assert read_answer_format(tmp_path) is None and check_answer_format(tmp_path, 4) is None  # a base: nothing to keep
    path = write_answer_format(tmp_path, 1)
    assert path == tmp_path / ANSWER_FORMAT_FILE and json.loads(path.read_text()) == {"decimals": 1}
    assert check_answer_format(tmp_path, 1) == {"decimals": 1}


def test_other_decimals_are_refused_with_both_named_and_the_fix(tmp_path):
    write_answer_format(tmp_path, 1)
    with pytest.raises(AnswerFormatError) as e:
        check_answer_format(tmp_path, 4)
    msg = str(e.value)
    assert str(tmp_path) in msg and "1 decimals" in msg and "decimals=4" in msg and "pass decimals=1" in msg


@pytest.mark.parametrize("text, named", [("{not json", "not JSON"), ('{"decimals": -1}', "-1"),
                                         ('{"decimals": "4"}', "'4'"), ('{"decimals": true}', "True"), ("[1]", "None")])
def test_a_malformed_record_is_an_error_naming_the_file(tmp_path, text, named):
    (tmp_path / ANSWER_FORMAT_FILE).write_text(text)
    with pytest.raises(AnswerFormatError) as e:
        read_answer_format(tmp_path)
    assert str(tmp_path / ANSWER_FORMAT_FILE) in str(e.value) and named in str(e.value)
