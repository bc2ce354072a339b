"""Malformed test data and arguments of ``fenicsx-drape fit``: a clear error naming the file,
the line and the column, exit code 2, nothing written."""

import pytest

from fenicsx_drape.cli import main
from fenicsx_drape.fit.csvdata import FitDataError
from fenicsx_drape.fit.testdata import (read_bias_extension, read_peirce, read_picture_frame,
                                        read_profile)

GOOD_BIAS = "displacement [mm],force [N]\n0,0\n5,0.5\n10,0.8\n15,0.9\n20,1.2\n25,1.7\n"


def write(tmp_path, text, name="data.csv"):
    p = tmp_path / name
    p.write_text(text)
    return p


@pytest.mark.parametrize("text, message", [
    ("", "empty"),
    ("# only a comment\n\n", "empty"),
    ("0,0\n1,0.1\n", "must name the columns"),
    ("displacement,load\n0,0\n1,0.1\n", "unknown column(s) 'load'"),
    ("displacement\n0\n1\n", "no column 'force'"),
    ("displacement,force\n0,0\n1,abc\n", "line 3: column 'force': expected a number, got 'abc'"),
    ("displacement,force\n0,0\n1,0.1,7\n", "line 3: 3 field(s), the header has 2"),
    ("displacement,force\n0,0\n1,nan\n", "line 3: column 'force': must be finite"),
    ("displacement,force\n0,0\n-1,0.1\n", "line 3: column 'displacement': must be >= 0"),
    ("displacement [in],force [N]\n0,0\n1,0.1\n", "column 'displacement' is in [in], expected [mm]"),
    ("displacement,force,force\n0,0,0\n1,1,1\n", "column 'force' given twice"),
    ("displacement,force\n0,0\n", "1 data row(s), at least 2 needed"),
])
def test_bias_extension_csv_errors(tmp_path, text, message):
    p = write(tmp_path, text)
    with pytest.raises(FitDataError) as exc:
        read_bias_extension(p)
    assert str(p) in str(exc.value)
    assert message in str(exc.value), str(exc.value)


def test_missing_file(tmp_path):
    with pytest.raises(FitDataError, match="not found"):
        read_bias_extension(tmp_path / "nope.csv")


def test_picture_frame_columns(tmp_path):
    p = write(tmp_path, "shear_angle [deg],force\n0,0\n10,1\n")
    with pytest.raises(FitDataError, match="displacement, force or shear_angle, shear_force"):
        read_picture_frame(p, 100.0)
    p = write(tmp_path, "shear_angle [rad],shear_force\n0,0\n0.1,1\n")
    with pytest.raises(FitDataError, match=r"is in \[rad\], expected \[deg\]"):
        read_picture_frame(p, 100.0)


def test_peirce_and_profile_errors(tmp_path):
    p = write(tmp_path, "direction,overhang\nwarp,200\nbias,180\n")
    with pytest.raises(FitDataError, match="line 3: column 'direction': expected one of warp, weft"):
        read_peirce(p)
    p = write(tmp_path, "direction,overhang\nwarp,0\n")
    with pytest.raises(FitDataError, match="must be > 0"):
        read_peirce(p)
    p = write(tmp_path, "direction,overhang,x\nwarp,100,1\nwarp,100,2\n")
    with pytest.raises(FitDataError, match="no column 'z'"):
        read_profile(p)


def run_cli(*argv):
    return main(["fit", *argv])


def test_cli_errors_exit_2(tmp_path, capsys):
    good = write(tmp_path, GOOD_BIAS, "bias.csv")
    cases = [
        (["shear", "--bias-extension", str(good), "--length", "150"], "needs --length and --width"),
        (["shear", "--bias-extension", str(good), "--length", "90", "--width", "50"],
         "length >= 2 × width"),
        (["shear", "--bias-extension", str(good), "--length", "60", "--width", "30"],
         "outside [0, 12.43) mm"),
        (["shear", "--bias-extension", str(good), "--length", "150", "--width", "50",
          "--degree", "8"], "6 data point(s) for 9 parameters"),
        (["shear", "--bias-extension", str(good), "--length", "150", "--width", "50",
          "--max-shear", "0"], None),
        (["shear", "--picture-frame", str(good)], "needs --side"),
        (["shear", "--bias-extension", str(tmp_path / "missing.csv"), "--length", "150",
          "--width", "50"], "not found"),
        (["bending", "--peirce", str(write(tmp_path, "direction,overhang\nwarp,200\n", "p.csv")),
          "--areal-density", "0.63"], "units are t/mm²"),
        (["bending", "--profile", str(write(tmp_path, "direction,overhang,x,z\nwarp,100,50,5\n"
                                                       "warp,100,90,10\n", "up.csv")),
          "--areal-density", "6.3e-10"], "z must be measured upward"),
        (["bending", "--profile", str(write(tmp_path, "direction,overhang,x,z\nwarp,100,50,-5\n"
                                                       "warp,100,190,-10\n", "far.csv")),
          "--areal-density", "6.3e-10"], "farther than the overhang"),
    ]
    for argv, message in cases:
        assert run_cli(*argv, "--output", str(tmp_path / "out"), "--quiet") == 2, argv
        err = capsys.readouterr().err
        assert "fenicsx-drape fit: error:" in err
        if message:
            assert message in err, (argv, err)
    assert not any((tmp_path / "out").glob("*_fit.*"))
