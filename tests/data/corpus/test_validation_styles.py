"""The validation styles stand to the styles that still train as the unseen styles stand to the seen ones."""
from hyperlora_core.data.corpus.style_contents import seen_styles
from hyperlora_core.data.corpus.styles import (UNSEEN_STYLES, VALIDATION_STYLES, nearest_style, style_distance,
                                               style_mean)


def _profile(held_out, training):
    arm_modes, hanging = [], []
    for name in held_out:
        (hanging if style_mean(name).arm_mode == "hang" else arm_modes).append(nearest_style(name, training)[1])
    return arm_modes, hanging


def test_style_distance_is_symmetric_zero_on_itself_and_counts_the_arm_mode():
    assert style_distance("LeanLeft", "LeanLeft") == 0.0
    assert style_distance("LeanLeft", "Zombie") == style_distance("Zombie", "LeanLeft")
    # LeanLeft and LeanRight differ in two parameters only, each mirrored: spine roll 0.76 / 0.02, neck roll 0.24 / 0.02
    assert abs(style_distance("LeanLeft", "LeanRight") - (38.0 ** 2 + 12.0 ** 2) ** 0.5) < 1e-9
    assert style_distance("Akimbo", "ArmsFolded") > 30.0 > style_distance("LeanLeft", "Neutral")


def test_validation_styles_look_like_the_unseen_ones_from_the_styles_that_train():
    seen = seen_styles()
    training = [s for s in seen if s not in VALIDATION_STYLES]
    unseen_arms, unseen_hanging = _profile(UNSEEN_STYLES, seen)
    val_arms, val_hanging = _profile(VALIDATION_STYLES, training)
    assert set(VALIDATION_STYLES) <= set(seen)
    # about the unseen share of arm modes (3 of 7), each as far from the nearest training style as theirs are
    assert len(val_arms) == 2 and len(unseen_arms) == 3
    assert all(min(unseen_arms) <= d <= max(unseen_arms) for d in val_arms), (val_arms, unseen_arms)
    assert all(min(unseen_hanging) <= d <= max(unseen_hanging) for d in val_hanging), (val_hanging, unseen_hanging)


def test_one_validation_style_is_the_mirror_of_a_style_that_trains_as_one_unseen_style_is():
    def mirrors(held_out, training):
        return [s for s in held_out for t in training
                if s.endswith("Right") and t == s.replace("Right", "Left")]
    seen = seen_styles()
    assert mirrors(UNSEEN_STYLES, seen) == ["LeanRight"]
    assert mirrors(VALIDATION_STYLES, [s for s in seen if s not in VALIDATION_STYLES]) == ["LimpRight"]
