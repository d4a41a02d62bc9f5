"""The reading rules (afpsim.reading): one message shape for every reader, naming the file, line and column."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from afpsim import files
from afpsim.errors import InputFileError, InputPathError
from afpsim.reading import MAX_TOML_INT, Column, read_table, read_text, read_toml

COLUMNS = (
    Column("t"),
    Column("s", empty=True),
    Column("k", kind="int", lo=0, hi=9),
    Column("e", kind="choice", choices=("add", "cut")),
)
GOOD = "t,s,k,e\n0.5,,1,add\n1.5,2.5,9,cut\n"


def _table(tmp_path: Path, text: str, **kwargs: bool) -> InputFileError | np.ndarray:
    path = tmp_path / "x.csv"
    path.write_text(text)
    try:
        return read_table(path, "x.csv", COLUMNS, **kwargs)["t"]
    except InputFileError as exc:
        return exc


def test_a_good_table_is_read_column_by_column(tmp_path: Path) -> None:
    path = tmp_path / "x.csv"
    path.write_text(GOOD + "\n\n")  # blank lines at the end are allowed
    table = read_table(path, "x.csv", COLUMNS, final_newline=True)
    assert len(table) == 2 and table.lines.tolist() == [2, 3]
    assert table["t"].tolist() == [0.5, 1.5] and np.isnan(table["s"][0]) and table["s"][1] == 2.5
    assert table["k"].dtype == np.int64 and table["k"].tolist() == [1, 9]
    assert table["e"].tolist() == ["add", "cut"]
    assert path.resolve() in files._INPUTS  # registered: no publish removes it


@pytest.mark.parametrize(
    ("text", "where", "words"),
    [
        ("t,s,k\n", "line 1", "header 't,s,k'"),
        (GOOD.replace("1.5,", "1.5x,"), "line 3, column 1 (t)", "'1.5x' is not a number"),
        (GOOD.replace("1.5,", "inf,"), "line 3, column 1 (t)", "a finite number"),
        (GOOD.replace(",9,", ",10,"), "line 3, column 3 (k)", "10; allowed: an integer 0 .. 9"),
        (GOOD.replace(",9,", f",{'9' * 400},"), "line 3, column 3 (k)", "more than 19 digits"),
        (GOOD.replace(",9,", ",9.0,"), "line 3, column 3 (k)", "'9.0'; allowed: an integer"),
        (GOOD.replace(",cut", ",explode"), "line 3, column 4 (e)", "'explode'; allowed: one of add, cut"),
        (GOOD.replace(",cut", ""), "line 3", "3 columns; allowed: 4"),
        (GOOD.replace("\n1.5", "\n\n1.5"), "line 3", "an empty line"),
        (GOOD.replace("1.5", "1\x005"), "line 3", "a NUL byte"),
        (GOOD.rstrip("\n"), "line 3", "no line end (the file was cut)"),
    ],
)
def test_each_malformed_table_names_file_line_and_column(tmp_path: Path, text: str, where: str, words: str) -> None:
    err = _table(tmp_path, text, final_newline=True)
    assert isinstance(err, InputFileError)
    assert str(err).startswith(f"x.csv {tmp_path / 'x.csv'}: {where}: ") and words in str(err), str(err)
    assert "\n" not in str(err)


def test_a_users_table_may_lack_the_last_line_end(tmp_path: Path) -> None:
    values = _table(tmp_path, GOOD.rstrip("\n"))
    assert isinstance(values, np.ndarray) and values.tolist() == [0.5, 1.5]


def test_toml_integers_beyond_64_bits_name_their_key(tmp_path: Path) -> None:
    path = tmp_path / "c.toml"
    path.write_text(f"[a]\nb = [1, {MAX_TOML_INT}]\n[[c]]\nd = -{MAX_TOML_INT + 1}\n")
    with pytest.raises(InputFileError, match=r"c\[0\]\.d is an integer of 19 digits; allowed: -9223372036854775807"):
        read_toml(path, "--config")
    path.write_text("a = 1\nb = [\n")
    with pytest.raises(InputFileError, match="not valid TOML"):
        read_toml(path, "--config")


def test_paths_and_special_files_are_refused_before_reading(tmp_path: Path) -> None:
    with pytest.raises(InputPathError, match="a NUL character in the path"):
        read_text(str(tmp_path / "a\x00b"), "plan file", 10)
    big = tmp_path / "big"
    with open(big, "wb") as f:
        f.truncate(11)
    with pytest.raises(InputPathError, match="11 bytes; allowed: at most 10 bytes"):
        read_text(big, "plan file", 10)
    with pytest.raises(InputPathError, match="a device, not a file"):
        read_text("/dev/zero", "plan file", 10)
