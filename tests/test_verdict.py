"""The report's verdicts: tolerance from the printed digits, the four kinds, signs."""

import pytest

from forearm_sim.reporting import verdict as v


@pytest.mark.parametrize(
    ("printed", "tolerance"),
    [
        ("1.39", 0.005 / 1.39),
        ("0.18", 0.005 / 0.18),
        ("65.33", 0.005 / 65.33),
        ("-6.7", 0.05 / 6.7),
    ],
)
def test_printed_tolerance_is_half_the_last_digit(printed, tolerance):
    assert v.printed_tolerance(printed) == pytest.approx(tolerance, rel=1e-12)


def test_compare_agrees_inside_the_printed_digits_and_not_outside():
    # 1.39 printed: [1.385, 1.395] agrees, just outside does not.
    assert v.compare(1.3949, "1.39").startswith(f"{v.AGREES} 0.35 %")
    assert v.compare(1.3851, "1.39").startswith(v.AGREES)
    assert v.compare(1.396, "1.39").startswith(f"{v.DISAGREES} +0.43 %")
    assert v.compare(1.38, "1.39").startswith(f"{v.DISAGREES} -0.72 %")


def test_compare_several_values_judges_the_worst_and_lists_each_gap():
    assert v.compare([0.18, 0.541], ["0.18", "0.54"]).startswith(v.AGREES)
    verdict = v.compare([1.282, 1.282], ["1.6", "1.46"], reason="overflow")
    assert verdict == f"{v.DISAGREES} -20 % / -12 %: overflow"
    with pytest.raises(ValueError, match="2 values of ours against 1 printed"):
        v.compare([1.0, 2.0], "1.0")


def test_an_extra_tolerance_adds_to_the_printed_digits():
    assert v.compare(1.1, "1.0").startswith(v.DISAGREES)
    assert v.compare(1.1, "1.0", tolerance=0.06).startswith(v.AGREES)  # 0.05 + 0.06


def test_construction_is_said_and_never_hides_a_disagreement():
    assert v.compare(0.64, "0.64", construction=True) == f"{v.BY_CONSTRUCTION}: {v.AGREES} < 0.01 %"
    bad = v.compare(0.70, "0.64", construction=True)
    assert bad.startswith(v.DISAGREES) and v.BY_CONSTRUCTION in bad


def test_ranges_sds_and_absolute_tolerances():
    assert v.within_range(0.198, 0.196, 0.206, what="the axis").startswith(v.AGREES)
    assert v.within_range(0.22, 0.196, 0.206, what="the axis").startswith(f"{v.DISAGREES} +6.8 %")
    assert v.within_sd(5.19, 7.1, 2.1).startswith(f"{v.AGREES} 1 SD (-27 %, -0.9 SD)")
    assert v.within_sd(3.81, 12.2, 3.7).startswith(f"{v.DISAGREES} -69 % (-2.3 SD)")
    assert v.within(31.6, 29.8, 3.0, unit="°", reason="r").startswith(f"{v.AGREES} 1.8°")
    assert v.within(33.0, 29.8, 3.0, unit="°", reason="r").startswith(v.DISAGREES)
    assert v.no_number("fig. 4.4").startswith(v.NO_NUMBER)
