"""The intent step: what a message to a robot asks for, before any VLM call.

Words that are not destinations — stop, where are you, what do you see, go back, hello — are
read from keyword tables (English, German, French, Spanish, Italian) and answered without the
VLM; anything else is a destination and goes to the VLM, in whatever language. A message to a
robot whose request is asking a question is first tried as the answer to it.

A phrase counts only when the whole message is made of it and of filler words ("please",
"now", the robot's name aside): "stop" stops, "go to the bus stop" is a destination.
"""

from __future__ import annotations

import re
import unicodedata
from collections.abc import Sequence
from dataclasses import dataclass
from enum import StrEnum

from shared.messages import Intent


class Talk(StrEnum):
    """Which short reply a chat message gets."""

    GREETING = "greeting"
    THANKS = "thanks"
    HELP = "help"
    UNCLEAR = "unclear"


@dataclass(frozen=True)
class Choice:
    """One answer a pending question offers, with what a typed answer may name it by."""

    index: int
    """What the answer means (an index into the request's detections)."""
    side: str | None = None
    """``left``, ``middle`` or ``right`` of the image, when the options differ by side."""
    distance_m: float | None = None
    words: str = ""
    """The VLM's words for it ("red chair"): "the red one" picks it."""


@dataclass(frozen=True)
class Reading:
    """What a message asks for."""

    intent: Intent
    talk: Talk | None = None
    """For ``chat``: which reply."""
    choice: int | None = None
    """For ``answer``: the chosen :attr:`Choice.index`; None: the user declined."""


def normalize(text: str) -> list[str]:
    """Lower-case words without accents or punctuation ("Où es-tu ?" -> ["ou", "es", "tu"])."""
    folded = unicodedata.normalize("NFKD", text.casefold())
    plain = "".join(c for c in folded if not unicodedata.combining(c))
    plain = plain.replace("ß", "ss").replace("'", " ").replace("’", " ")
    return re.findall(r"[a-z0-9]+", plain)


def _phrases(*items: str) -> tuple[tuple[str, ...], ...]:
    return tuple(tuple(normalize(item)) for item in items)


FILLER = frozenset(
    normalize(
        "please now right away immediately robot hey ok okay the a it that this there here "
        "you your all everything moment minute second just me for again "
        "bitte sofort jetzt mal doch kurz einen moment "
        "s il te plait vous svp maintenant tout de suite un peu "
        "por favor ahora mismo un momento "
        "per favore adesso subito un attimo"
    )
)
"""Words that may surround a phrase without making the message a destination."""

STOP = _phrases(
    "stop", "halt", "cancel", "abort", "wait", "freeze", "hold on", "hold", "stand still",
    "don't move", "do not move", "stop moving", "never mind", "forget it", "cancel that",
    "stopp", "anhalten", "halt an", "warte", "warten", "abbrechen", "stehen bleiben",
    "bleib stehen",
    "arrete", "arretez", "arrete toi", "attends", "attendez", "annule", "annuler", "stoppe",
    "para", "parate", "detente", "alto", "espera", "cancela", "no te muevas",
    "fermati", "ferma", "aspetta", "annulla", "alt", "basta",
)  # fmt: skip
WHERE = _phrases(
    "where are you", "where are you now", "where are you right now", "where r u", "your position",
    "your location", "what is your position", "what is your location", "where is the robot",
    "wo bist du", "wo bist du gerade", "wo befindest du dich", "deine position",
    "ou es tu", "ou etes vous", "ou es tu maintenant", "ta position",
    "donde estas", "donde te encuentras", "tu posicion",
    "dove sei", "dove ti trovi", "la tua posizione",
)  # fmt: skip
DESCRIBE = _phrases(
    "what do you see", "what can you see", "what do you see now", "what is in front of you",
    "what s in front of you", "describe what you see", "describe the scene", "describe",
    "what are you looking at", "tell me what you see", "look",
    "was siehst du", "was kannst du sehen", "beschreibe was du siehst",
    "que vois tu", "qu est ce que tu vois", "que voyez vous", "decris ce que tu vois",
    "que ves", "que puedes ver", "describe lo que ves",
    "cosa vedi", "che cosa vedi", "descrivi cosa vedi",
)  # fmt: skip
GO_BACK = _phrases(
    "go back", "come back", "take me back", "return", "go back to where you started",
    "go back to the start", "go back to where you were", "back to the start", "back",
    "return to the start", "return to where you started", "go back where you came from",
    "geh zuruck", "komm zuruck", "fahr zuruck", "zuruck", "zuruck zum start",
    "reviens", "retourne", "reviens en arriere", "retour",
    "vuelve", "regresa", "vuelve atras", "volver",
    "torna", "torna indietro", "ritorna", "vieni qui",
)  # fmt: skip
GREETINGS = _phrases(
    "hello", "hi", "hey", "hey there", "hello there", "good morning", "good afternoon",
    "good evening", "hallo", "guten tag", "guten morgen", "servus", "moin", "bonjour",
    "salut", "bonsoir", "hola", "buenos dias", "buenas tardes", "ciao", "buongiorno", "salve",
)  # fmt: skip
THANKS = _phrases(
    "thanks", "thank you", "thank you very much", "cheers", "great", "good job", "well done",
    "danke", "danke schon", "vielen dank", "merci", "merci beaucoup", "gracias",
    "muchas gracias", "grazie", "grazie mille",
)  # fmt: skip
HELP = _phrases(
    "help", "what can you do", "who are you", "how does this work", "what are you",
    "hilfe", "was kannst du", "aide", "que sais tu faire", "ayuda", "que puedes hacer", "aiuto",
    "cosa sai fare",
)  # fmt: skip

YES = frozenset(
    normalize("yes yeah yep sure go go there ja jawohl oui ouais si vale claro va bene certo")
)
NO = frozenset(
    normalize(
        "no nope neither none nothing nah nein keinen keine non aucun ninguno ninguna "
        "nessuno niente nada"
    )
)
LEFT = frozenset(normalize("left links linke linken gauche izquierda izquierdo sinistra"))
RIGHT = frozenset(normalize("right rechts rechte rechten droite derecha derecho destra"))
MIDDLE = frozenset(normalize("middle centre center mitte milieu centro mezzo"))
NEAR = frozenset(
    normalize(
        "nearest closest near nearer closer close naheste nachste naher proche cercano cercana "
        "vicino vicina"
    )
)
FAR = frozenset(
    normalize(
        "farthest furthest far farther further weiteste entfernteste weiter loin lejano lejana "
        "lontano lontana"
    )
)
ORDINALS: dict[str, int] = {
    **{w: 0 for w in normalize("1 first one erste premier primero prima primo uno eins")},
    **{w: 1 for w in normalize("2 second two zweite deuxieme segundo seconda secondo due zwei")},
    **{w: 2 for w in normalize("3 third three dritte troisieme tercero terza terzo tre drei")},
    **{w: 3 for w in normalize("4 fourth four vierte quatrieme cuarto quarta quarto quattro")},
}


def _matches(words: list[str], phrases: tuple[tuple[str, ...], ...]) -> bool:
    """Whether ``words`` is one of ``phrases`` with only filler words around it."""
    for phrase in phrases:
        n = len(phrase)
        for start in range(len(words) - n + 1):
            if tuple(words[start : start + n]) == phrase:
                rest = words[:start] + words[start + n :]
                if all(w in FILLER for w in rest):
                    return True
    return False


def read(text: str, pending: Sequence[Choice] | None = None) -> Reading:
    """Say what ``text`` asks for; ``pending``: the choices of a question awaiting an answer."""
    words = normalize(text)
    if _matches(words, STOP):
        return Reading(Intent.STOP)
    if pending:
        answer = read_answer(words, pending)
        if answer is not None:
            return answer
    if not words or not any(c.isalpha() for c in text):
        return Reading(Intent.CHAT, talk=Talk.UNCLEAR)
    for phrases, intent in ((WHERE, Intent.WHERE), (DESCRIBE, Intent.DESCRIBE)):
        if _matches(words, phrases):
            return Reading(intent)
    if _matches(words, GO_BACK):
        return Reading(Intent.GO_BACK)
    for phrases, talk in ((GREETINGS, Talk.GREETING), (THANKS, Talk.THANKS), (HELP, Talk.HELP)):
        if _matches(words, phrases):
            return Reading(Intent.CHAT, talk=talk)
    return Reading(Intent.NAVIGATE)


def read_answer(words: list[str], choices: Sequence[Choice]) -> Reading | None:
    """Read ``words`` as the answer to a question offering ``choices``; None: it is not one.

    Sides, distances, ordinals and the VLM's words for each choice pick one; yes picks the only
    one; no declines. An answer must be short (up to eight words): a longer message is a new
    request.
    """
    if not words or len(words) > 8:
        return None
    said = set(words)
    picks: list[int] = []
    sides = [c.side for c in choices]
    for side_words, side in ((LEFT, "left"), (RIGHT, "right"), (MIDDLE, "middle")):
        if said & side_words and side in sides:
            picks.append(sides.index(side))
    ranked = [i for i, c in enumerate(choices) if c.distance_m is not None]
    if ranked and said & NEAR:
        picks.append(min(ranked, key=lambda i: choices[i].distance_m or 0.0))
    if ranked and said & FAR:
        picks.append(max(ranked, key=lambda i: choices[i].distance_m or 0.0))
    for word in words:
        if word in ORDINALS and ORDINALS[word] < len(choices):
            # "one" alone is no ordinal in "the red one".
            if word == "one" and len(words) > 1:
                continue
            picks.append(ORDINALS[word])
    if not picks:
        described = [len(said & set(normalize(c.words)) - FILLER) for c in choices]
        best = max(described, default=0)
        if best and described.count(best) == 1:
            picks.append(described.index(best))
    if len(set(picks)) == 1:
        return Reading(Intent.ANSWER, choice=choices[picks[0]].index)
    if picks:
        return None  # contradictory: ask again as a new request would
    if said & NO:
        return Reading(Intent.ANSWER, choice=None)
    if len(choices) == 1 and said & YES and said <= YES | FILLER:
        return Reading(Intent.ANSWER, choice=choices[0].index)
    return None


NEAREST = _phrases(
    "nearest", "closest", "nachste", "nachsten", "naheste", "plus proche", "mas cercano",
    "mas cercana", "piu vicino", "piu vicina",
)  # fmt: skip
FARTHEST = _phrases(
    "farthest", "furthest", "weiteste", "entfernteste", "plus loin", "plus eloigne",
    "plus eloignee", "mas lejano", "mas lejana", "piu lontano", "piu lontana",
)  # fmt: skip


def _contains(words: list[str], phrases: tuple[tuple[str, ...], ...]) -> bool:
    return any(
        tuple(words[i : i + len(p)]) == p for p in phrases for i in range(len(words) - len(p) + 1)
    )


def distance_word(text: str) -> str | None:
    """``nearest`` or ``farthest`` when the request picks by distance, else None.

    Superlatives only: "the chair near the window" picks by what the image shows (the VLM).
    """
    words = normalize(text)
    if _contains(words, NEAREST):
        return "nearest"
    if _contains(words, FARTHEST):
        return "farthest"
    return None


CHAT_REPLIES: dict[Talk, str] = {
    Talk.GREETING: "Hello! Tell me where to go — “take me to the mailbox” — or ask “where are "
    "you?” or “what do you see?”.",
    Talk.THANKS: "You're welcome!",
    Talk.HELP: "I can take you to what I see: name a thing or a place (“go to the chair on the "
    "left”, “I want to sit”). I also answer “where are you?” and “what do you see?”, "
    "“stop” stops me and “go back” returns to where I started.",
    Talk.UNCLEAR: "I did not understand that. Tell me a thing or a place to go to, for example "
    "“take me to the mailbox”.",
}
"""The short reply each kind of chat message gets."""
