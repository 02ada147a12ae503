"""Captions in HumanML3D's voice, and its ``caption#tokens#from#to`` line format.

Each action has several sentence templates; a clip's captions fill them with a subject (a person,
a man, someone...), the matching possessive, an adverb for its pace, the side or direction it used,
and a count. Tokens are ``lemma/POS`` like the dataset's (spaCy universal tags), from a small
hand-made lexicon; ``from#to`` is ``0.0#0.0`` (the caption describes the whole clip).
"""
from __future__ import annotations

import re

import numpy as np

# subject, possessive, object
SUBJECTS = (
    ("a person", "their", "them"), ("a person", "his", "him"), ("a man", "his", "him"),
    ("the man", "his", "him"), ("a woman", "her", "her"), ("someone", "their", "them"),
    ("the person", "their", "them"), ("a figure", "its", "it"), ("he", "his", "him"), ("she", "her", "her"),
)
ADVERBS = {
    "slow": ("slowly", "at a slow pace", "carefully", "leisurely"),
    "fast": ("quickly", "fast", "briskly", "at a fast pace", "in a hurry"),
    "normal": ("", "", "", "steadily", "at a normal pace"),
}
TIMES = {1: ("", " once"), 2: (" twice", " two times"), 3: (" three times",), 4: (" four times",),
         5: (" five times",), 6: (" six times",)}
NUMBERS = {1: "one", 2: "two", 3: "three", 4: "four", 5: "five", 6: "six"}

TEMPLATES: dict[str, tuple[str, ...]] = {
    "walk_forward": ("{S} walks forward{adv}", "{S} is walking straight ahead{adv}",
                     "{S} takes several steps forward{adv}",
                     "{S} walks in a straight line{adv}", "{S} walks forward{adv} with {P} arms swinging at {P} sides"),
    "walk_backward": ("{S} walks backward{adv}", "{S} takes a few steps back{adv}", "{S} is walking backwards{adv}",
                      "{S} moves backwards{adv} without turning around"),
    "sidestep_left": ("{S} sidesteps to the left{adv}", "{S} steps sideways to the left",
                      "{S} shuffles to {P} left side",
                      "{S} moves sideways to the left{adv}", "{S} side steps to {P} left"),
    "sidestep_right": ("{S} sidesteps to the right{adv}", "{S} steps sideways to the right",
                       "{S} shuffles to {P} right side",
                       "{S} moves sideways to the right{adv}", "{S} side steps to {P} right"),
    "side_shuffle": ("{S} shuffles quickly to the {side}", "{S} runs sideways to the {side}",
                     "{S} moves fast sideways to {P} {side}", "{S} quickly side steps to the {side}"),
    "run": ("{S} runs forward{adv}", "{S} is running{adv}", "{S} jogs forward{adv}", "{S} runs straight ahead{adv}",
            "{S} runs forward{adv} while swinging {P} arms"),
    "run_backward": ("{S} runs backward{adv}", "{S} jogs backwards", "{S} is running backwards{adv}",
                     "{S} quickly moves backward"),
    "jog_in_place": ("{S} jogs in place", "{S} runs on the spot while swinging {P} arms", "{S} is jogging in place",
                     "{S} jogs in place while swinging {P} arms"),
    "turn_around": ("{S} turns around", "{S} turns around to the {side}", "{S} turns 180 degrees to {P} {side}",
                    "{S} turns around and faces the other way"),
    "turn_walk": ("{S} walks forward, turns around and walks back",
                  "{S} walks forward then turns around and comes back",
                  "{S} walks, turns to the {side} and walks back the way {P2} came"),
    "walk_circle": ("{S} walks in a circle{adv}", "{S} walks around in a circle to the {side}",
                    "{S} walks in a {clock} circle", "{S} is walking in a circle{adv}"),
    "stand_idle": ("{S} stands still", "{S} stands in place and looks around", "{S} is standing idle",
                   "{S} stands and shifts {P} weight from one foot to the other",
                   "{S} stands with {P} arms at {P} sides"),
    "wave": ("{S} waves with {P} {side} hand", "{S} raises {P} {side} hand and waves",
             "{S} waves hello with the {side} arm",
             "{S} lifts {P} {side} arm and waves it"),
    "wave_both": ("{S} waves with both hands", "{S} raises both hands and waves",
                  "{S} waves both arms above {P} shoulders"),
    "clap": ("{S} claps {P} hands", "{S} is clapping in front of {P} chest", "{S} claps {P} hands together",
             "{S} stands and claps"),
    "raise_arms": ("{S} raises both arms above {P} head{times}", "{S} lifts {P} arms up and puts them down{times}",
                   "{S} stretches {P} arms over {P} head{times}"),
    "raise_arm": ("{S} raises {P} {side} arm over {P} head{times}", "{S} lifts {P} {side} hand up high{times}",
                  "{S} puts {P} {side} arm up and then down{times}"),
    "punch": ("{S} punches forward with {P} {side} hand", "{S} throws punches with {P} {side} fist",
              "{S} punches the air in front of {O} with {P} {side} arm"),
    "punch_both": ("{S} throws punches with both fists", "{S} is boxing", "{S} punches the air in front of {O}",
                   "{S} punches forward with both hands"),
    "kick": ("{S} kicks with {P} {side} leg{times}", "{S} kicks forward with the {side} foot{times}",
             "{S} performs a kick with {P} {side} leg", "{S} kicks something in front of {O} with {P} {side} foot"),
    "squat": ("{S} squats down and stands back up{times}", "{S} does {num} squats", "{S} squats{times}",
              "{S} bends {P} knees and squats down{times}"),
    "bow": ("{S} bows{times}", "{S} bends forward at the waist and straightens up", "{S} bows down{times}",
            "{S} takes a bow"),
    "jump": ("{S} jumps up and down{times}", "{S} jumps in place{times}", "{S} jumps straight up{times}"),
    "jump_forward": ("{S} jumps forward{times}", "{S} hops forward with both feet", "{S} leaps forward{times}"),
    "jumping_jacks": ("{S} does jumping jacks", "{S} is doing jumping jacks", "{S} performs jumping jacks in place"),
}

# word -> (lemma, POS)
LEXICON = {
    "a": ("a", "DET"), "the": ("the", "DET"), "his": ("his", "DET"), "her": ("her", "DET"),
    "their": ("their", "DET"), "its": ("its", "DET"), "person": ("person", "NOUN"), "man": ("man", "NOUN"),
    "woman": ("woman", "NOUN"), "figure": ("figure", "NOUN"), "someone": ("someone", "PRON"),
    "he": ("he", "PRON"), "she": ("she", "PRON"), "they": ("they", "PRON"), "him": ("him", "PRON"),
    "them": ("they", "PRON"),
    "it": ("it", "PRON"), "something": ("something", "PRON"), "is": ("be", "AUX"),
    "and": ("and", "CCONJ"), "then": ("then", "ADV"), "while": ("while", "SCONJ"), "without": ("without", "ADP"),
    "with": ("with", "ADP"), "to": ("to", "ADP"), "in": ("in", "ADP"), "at": ("at", "ADP"), "on": ("on", "ADP"),
    "of": ("of", "ADP"), "from": ("from", "ADP"), "over": ("over", "ADP"), "above": ("above", "ADP"),
    "around": ("around", "ADV"), "forward": ("forward", "ADV"), "backward": ("backward", "ADV"),
    "backwards": ("backwards", "ADV"), "back": ("back", "ADV"), "sideways": ("sideways", "ADV"),
    "ahead": ("ahead", "ADV"), "straight": ("straight", "ADV"), "up": ("up", "ADP"), "down": ("down", "ADP"),
    "together": ("together", "ADV"), "still": ("still", "ADV"), "high": ("high", "ADV"), "idle": ("idle", "ADJ"),
    "slowly": ("slowly", "ADV"), "carefully": ("carefully", "ADV"), "leisurely": ("leisurely", "ADV"),
    "quickly": ("quickly", "ADV"), "fast": ("fast", "ADV"), "briskly": ("briskly", "ADV"),
    "steadily": ("steadily", "ADV"), "once": ("once", "ADV"), "twice": ("twice", "ADV"),
    "times": ("time", "NOUN"), "slow": ("slow", "ADJ"), "normal": ("normal", "ADJ"), "pace": ("pace", "NOUN"),
    "hurry": ("hurry", "NOUN"), "left": ("left", "ADJ"), "right": ("right", "ADJ"), "both": ("both", "DET"),
    "other": ("other", "ADJ"), "one": ("one", "NUM"), "two": ("two", "NUM"), "three": ("three", "NUM"),
    "four": ("four", "NUM"), "five": ("five", "NUM"), "six": ("six", "NUM"), "180": ("180", "NUM"),
    "several": ("several", "ADJ"), "few": ("few", "ADJ"), "line": ("line", "NOUN"), "arms": ("arm", "NOUN"),
    "arm": ("arm", "NOUN"), "hand": ("hand", "NOUN"), "hands": ("hand", "NOUN"), "fist": ("fist", "NOUN"),
    "fists": ("fist", "NOUN"), "leg": ("leg", "NOUN"), "foot": ("foot", "NOUN"), "feet": ("foot", "NOUN"),
    "head": ("head", "NOUN"), "chest": ("chest", "NOUN"), "shoulders": ("shoulder", "NOUN"),
    "sides": ("side", "NOUN"), "side": ("side", "NOUN"), "knees": ("knee", "NOUN"), "waist": ("waist", "NOUN"),
    "weight": ("weight", "NOUN"), "air": ("air", "NOUN"), "front": ("front", "NOUN"), "spot": ("spot", "NOUN"),
    "place": ("place", "NOUN"), "circle": ("circle", "NOUN"), "degrees": ("degree", "NOUN"), "way": ("way", "NOUN"),
    "kick": ("kick", "NOUN"), "bow": ("bow", "NOUN"),
    "jumping": ("jumping", "NOUN"), "jacks": ("jack", "NOUN"), "hello": ("hello", "INTJ"),
    "clockwise": ("clockwise", "ADJ"), "counterclockwise": ("counterclockwise", "ADJ"),
    "walks": ("walk", "VERB"), "walking": ("walk", "VERB"), "takes": ("take", "VERB"), "moves": ("move", "VERB"),
    "turning": ("turn", "VERB"), "turns": ("turn", "VERB"), "sidesteps": ("sidestep", "VERB"),
    "shuffles": ("shuffle", "VERB"), "runs": ("run", "VERB"), "running": ("run", "VERB"), "jogs": ("jog", "VERB"),
    "jogging": ("jog", "VERB"), "swinging": ("swing", "VERB"), "faces": ("face", "VERB"), "came": ("come", "VERB"),
    "comes": ("come", "VERB"), "stands": ("stand", "VERB"), "standing": ("stand", "VERB"), "looks": ("look", "VERB"),
    "shifts": ("shift", "VERB"), "waves": ("wave", "VERB"), "raises": ("raise", "VERB"), "lifts": ("lift", "VERB"),
    "claps": ("clap", "VERB"), "clapping": ("clap", "VERB"), "puts": ("put", "VERB"), "stretches": ("stretch", "VERB"),
    "punches": ("punch", "VERB"), "throws": ("throw", "VERB"), "boxing": ("box", "VERB"), "kicks": ("kick", "VERB"),
    "performs": ("perform", "VERB"), "does": ("do", "VERB"), "doing": ("do", "VERB"), "squats": ("squat", "VERB"),
    "bends": ("bend", "VERB"), "straightens": ("straighten", "VERB"), "bows": ("bow", "VERB"),
    "jumps": ("jump", "VERB"), "hops": ("hop", "VERB"), "leaps": ("leap", "VERB"), "steps": ("step", "VERB"),
}
# Words used both ways: a verb right after the subject (or after "side"), a noun elsewhere.
_VERB_AFTER_SUBJECT = {"steps", "squats"}
_SUBJECT_WORDS = {"person", "man", "woman", "someone", "figure", "he", "she", "side"}
_SIDE_SWAP = {"left": "right", "right": "left", "clockwise": "counterclockwise", "counterclockwise": "clockwise"}


def _template_key(action: str, params: dict) -> str:
    if action == "turn_around" and not params.get("in_place", True):
        return "turn_walk"
    if action == "wave" and params.get("side") == "both":
        return "wave_both"
    if action == "punch" and params.get("side") == "both":
        return "punch_both"
    if action == "raise_arms" and params.get("side") != "both":
        return "raise_arm"
    if action == "jump" and params.get("distance", 0.0) > 0:
        return "jump_forward"
    return action


def _fill(template: str, params: dict, rng: np.random.Generator) -> str:
    subj, poss, obj = SUBJECTS[int(rng.integers(len(SUBJECTS)))]
    adv = str(rng.choice(ADVERBS[params.get("pace", "normal")]))
    count = int(params.get("count", 1))
    side = params.get("side", params.get("turn", "right"))
    pronoun = {"their": "they", "his": "he", "her": "she", "its": "it"}[poss]
    text = template.format(
        S=subj, P=poss, O=obj, P2=pronoun, adv=(" " + adv) if adv else "", side=side,
        times=str(rng.choice(TIMES.get(count, ("",)))), num=NUMBERS.get(count, "some"),
        clock="counterclockwise" if side == "left" else "clockwise",
    )
    return text


def make_captions(action: str, params: dict, rng: np.random.Generator, n: int = 3) -> list[str]:
    """``n`` captions for a clip (distinct templates while there are enough), lower case."""
    templates = TEMPLATES[_template_key(action, params)]
    order = rng.permutation(len(templates))
    out = []
    for k in range(n):
        text = _fill(templates[order[k % len(order)]], params, rng)
        out.append(text + ("." if rng.random() < 0.7 else ""))
    return out


def tokens(text: str) -> list[str]:
    """``lemma/POS`` tokens of a caption (punctuation dropped)."""
    words = re.findall(r"[a-z0-9]+", text.lower())
    out = []
    for i, word in enumerate(words):
        lemma, pos = LEXICON.get(word, (word, "NOUN"))
        if word in _VERB_AFTER_SUBJECT:
            pos = "VERB" if i > 0 and words[i - 1] in _SUBJECT_WORDS else "NOUN"
            lemma = word[:-1]
        out.append(f"{lemma}/{pos}")
    return out


def caption_line(text: str) -> str:
    """One line of a HumanML3D ``texts/<id>.txt`` file."""
    return f"{text}#{' '.join(tokens(text))}#0.0#0.0"


def mirror_caption(text: str) -> str:
    """The caption of the left/right mirrored clip: left and right (and clockwise) swapped."""
    return re.sub(r"\b(left|right|clockwise|counterclockwise)\b", lambda m: _SIDE_SWAP[m.group(1)], text)


# Template keys that are variants of one action (see _template_key).
_TEMPLATE_ACTION = {"turn_walk": "turn_around", "wave_both": "wave", "punch_both": "punch", "raise_arm": "raise_arms",
                    "jump_forward": "jump"}
_SLOT = {
    "S": "(?:" + "|".join(sorted({re.escape(s) for s, _, _ in SUBJECTS})) + ")",
    "P": "(?:their|his|her|its)", "O": "(?:them|him|her|it)", "P2": "(?:they|he|she|it)",
    "adv": "(?:" + "|".join(re.escape(" " + a) for a in sorted({a for v in ADVERBS.values() for a in v if a})) + ")?",
    "times": "(?:" + "|".join(re.escape(t) for t in sorted({t for v in TIMES.values() for t in v if t})) + ")?",
    "side": "(?:left|right)", "num": "(?:" + "|".join(sorted(NUMBERS.values())) + "|some)",
    "clock": "(?:counterclockwise|clockwise)",
}
_PATTERNS: list[tuple[str, re.Pattern]] = []


def caption_action(text: str) -> str | None:
    """The corpus action whose caption template ``text`` fills (its mirrored form too); None when it fills no
    template (a caption from elsewhere, e.g. real HumanML3D) or templates of two actions."""
    if not _PATTERNS:
        for key, templates in TEMPLATES.items():
            for template in templates:
                parts = re.split(r"\{([A-Za-z0-9]+)\}", template)  # literal, slot, literal, ...
                body = "".join(re.escape(p) if i % 2 == 0 else _SLOT[p] for i, p in enumerate(parts))
                _PATTERNS.append((_TEMPLATE_ACTION.get(key, key), re.compile(rf"{body}\.?")))
    line = text.strip().lower()
    found = {action for action, pattern in _PATTERNS if pattern.fullmatch(line)}
    return found.pop() if len(found) == 1 else None
