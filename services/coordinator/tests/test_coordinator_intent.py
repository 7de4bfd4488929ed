"""The intent step and the dialogue's pure parts: what a message asks, what to ask back."""

from __future__ import annotations

import pytest

from coordinator.core.dialogue import (
    ArrivalView,
    Candidate,
    in_front,
    most_central,
    pick_by_distance,
    plural,
    several_question,
    sides,
    unmet_question,
)
from coordinator.core.intent import Choice, Talk, distance_word, read
from shared.messages import BBox, Detection, Intent

WIDTH = 640


@pytest.mark.parametrize(
    ("text", "intent"),
    [
        ("stop", Intent.STOP),
        ("Stop!", Intent.STOP),
        ("please stop now", Intent.STOP),
        ("cancel that", Intent.STOP),
        ("Wait", Intent.STOP),
        ("don't move", Intent.STOP),
        ("Halt!", Intent.STOP),
        ("Arrête !", Intent.STOP),
        ("stopp bitte", Intent.STOP),
        ("fermati", Intent.STOP),
        ("Can you go to the bus stop, please?", Intent.NAVIGATE),
        ("stop at the mailbox", Intent.NAVIGATE),
        ("Where are you?", Intent.WHERE),
        ("where are you right now", Intent.WHERE),
        ("Wo bist du?", Intent.WHERE),
        ("Où es-tu ?", Intent.WHERE),
        ("¿Dónde estás?", Intent.WHERE),
        ("What do you see?", Intent.DESCRIBE),
        ("what's in front of you", Intent.DESCRIBE),
        ("Was siehst du?", Intent.DESCRIBE),
        ("qué ves", Intent.DESCRIBE),
        ("go back", Intent.GO_BACK),
        ("Come back please", Intent.GO_BACK),
        ("take me back", Intent.GO_BACK),
        ("komm zurück", Intent.GO_BACK),
        ("go back to the kitchen", Intent.NAVIGATE),
        ("hello", Intent.CHAT),
        ("Hi there!", Intent.CHAT),
        ("thank you", Intent.CHAT),
        ("Bonjour", Intent.CHAT),
        ("???", Intent.CHAT),
        ("what can you do?", Intent.CHAT),
        ("I need to send a letter", Intent.NAVIGATE),
        ("Bring mich zum Briefkasten", Intent.NAVIGATE),
        ("I want to watch TV", Intent.NAVIGATE),
    ],
)
def test_read_tells_destinations_from_other_words(text: str, intent: Intent) -> None:
    assert read(text).intent is intent


def test_chat_says_which_reply() -> None:
    assert read("hello").talk is Talk.GREETING
    assert read("thanks!").talk is Talk.THANKS
    assert read("help").talk is Talk.HELP
    assert read("...").talk is Talk.UNCLEAR


CHAIRS = [
    Choice(index=0, side="left", distance_m=3.1, words="red chair"),
    Choice(index=1, side="right", distance_m=4.0, words="green chair"),
]


@pytest.mark.parametrize(
    ("text", "choice"),
    [
        ("the left one", 0),
        ("Right", 1),
        ("the one on the right", 1),
        ("links", 0),
        ("à droite", 1),
        ("the red one", 0),
        ("green", 1),
        ("the closer one", 0),
        ("the far one", 1),
        ("the second", 1),
        ("1", 0),
        ("no", None),
        ("neither", None),
    ],
)
def test_read_takes_a_short_message_as_the_answer(text: str, choice: int | None) -> None:
    reading = read(text, CHAIRS)
    assert reading.intent is Intent.ANSWER
    assert reading.choice == choice


def test_what_is_not_an_answer_is_read_as_ever() -> None:
    assert read("take me to the mailbox instead", CHAIRS).intent is Intent.NAVIGATE
    assert read("stop", CHAIRS).intent is Intent.STOP
    assert read("where are you?", CHAIRS).intent is Intent.WHERE
    # Both sides named: no single answer.
    assert read("left or right", CHAIRS).intent is Intent.NAVIGATE


def test_yes_answers_a_question_of_one_option() -> None:
    one = [Choice(index=2, words="blue mailbox")]
    assert read("yes", one) == read("yes please", one)
    assert read("yes", one).choice == 2
    assert read("yes", CHAIRS).intent is Intent.NAVIGATE  # which one?


def test_distance_words_are_superlatives_only() -> None:
    assert distance_word("go to the nearest chair") == "nearest"
    assert distance_word("the closest one") == "nearest"
    assert distance_word("la chaise la plus proche") == "nearest"
    assert distance_word("the farthest chair") == "farthest"
    assert distance_word("the chair near the window") is None
    assert distance_word("go to the chair") is None


def detection(x0: float, x1: float, label: str = "chair", words: str | None = None) -> Detection:
    return Detection(
        label=label, bbox=BBox(x_min=x0, y_min=100, x_max=x1, y_max=300), description=words
    )


def test_several_question_names_side_and_distance() -> None:
    candidates = [
        Candidate(index=0, detection=detection(400, 500, words="green chair"), distance_m=4.0),
        Candidate(index=1, detection=detection(50, 150, words="red chair"), distance_m=3.1),
    ]
    question, choices = several_question("chair", candidates, WIDTH, 60.0)
    assert question.text == (
        "I see two chairs: the green chair on the right, 4.0 m away, "
        "or the red chair on the left, 3.1 m away?"
    )
    assert [o.index for o in question.options] == [0, 1]
    assert [c.side for c in choices] == ["right", "left"]
    assert read("the left one", choices).choice == 1
    assert pick_by_distance(candidates, "nearest") == 1
    assert pick_by_distance(candidates, "farthest") == 0


def test_sides_of_many_keep_only_the_unshared() -> None:
    xs = [(10, 50), (60, 100), (300, 340), (560, 600)]
    candidates = [Candidate(index=i, detection=detection(a, b)) for i, (a, b) in enumerate(xs)]
    assert sides(candidates, WIDTH) == [None, None, "middle", "right"]
    assert pick_by_distance(candidates, "nearest") is None


def test_unmet_question_says_what_is_there() -> None:
    seen = [Candidate(index=0, detection=detection(200, 300, "mailbox", "blue mailbox"))]
    question, choices = unmet_question("the mailbox I can see is blue, not red", seen, WIDTH, 60)
    assert question.text == "The mailbox I can see is blue, not red. Shall I go there anyway?"
    assert question.options[0].label == "Yes, go to the blue mailbox"
    assert read("yes", choices).choice == 0
    assert read("no thanks", choices).choice is None


def test_plural() -> None:
    assert [plural(w) for w in ("chair", "box", "person", "bus stop", "lorry")] == [
        "chairs",
        "boxes",
        "people",
        "bus stops",
        "lorries",
    ]


def test_in_front_wants_a_central_box_near_enough() -> None:
    central = detection(250, 400)
    aside = detection(10, 150)
    assert in_front(ArrivalView(central, 0.8), WIDTH, 1.3)
    assert not in_front(ArrivalView(central, 2.5), WIDTH, 1.3)
    assert not in_front(ArrivalView(central, None), WIDTH, 1.3)
    assert not in_front(ArrivalView(aside, 0.8), WIDTH, 1.3)
    assert most_central([aside, central], WIDTH) == 1
    assert most_central([], WIDTH) is None
