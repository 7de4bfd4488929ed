"""Which known class a request means, chosen with a real sentence embedder (all-MiniLM-L6-v2).

Every known class (the built-in ``DEFAULT_DESCRIPTIONS`` unless switched off, the labels in
``settings.descriptions`` and the labels visible in the frame) is scored by the best cosine
similarity between the request and the class's phrases; a class the request names as a word gets
``word_match_bonus``; a class named only as a spatial reference ("next to a mailbox") is a
landmark, cut out of the text and named in the reply instead; below ``match_threshold`` nothing
is chosen.
"""

from __future__ import annotations

import logging
import math
import re
import threading
from collections.abc import Callable, Sequence
from dataclasses import dataclass

from sim_robot.core.embedder import FloatArray, SentenceEmbedder
from sim_robot.core.ground_truth import VisibleObject
from sim_robot.vlm_server.pick import ADJECTIVES, Pick, in_image_order, pick
from sim_robot.vlm_server.settings import VlmServerSettings

log = logging.getLogger(__name__)

DEFAULT_DESCRIPTIONS: dict[str, str] = {
    "person": "a person; a man or a male; a woman or a female; someone's father or mother; "
    "a human being",
    "mailbox": "a mailbox where letters are posted to send them",
    "bus stop": "a bus stop where people wait to catch a bus",
    "microwave": "a microwave oven to heat up food",
    "chair": "a chair to sit on",
    "table": "a table to put things on or to eat at",
    "sofa": "a sofa or couch to sit and relax on",
    "refrigerator": "a fridge that keeps food and drinks cold",
    "door": "a door to enter or leave a room",
    "bed": "a bed to sleep or lie down on",
    "tv": "a television screen to watch shows",
    "sink": "a sink with a tap to wash hands or dishes",
    "toilet": "a toilet in the bathroom",
    "trash can": "a trash can or bin to throw rubbish away",
    "potted plant": "a potted plant with green leaves",
    "bench": "a bench to sit on outdoors",
    "car": "a car parked or on the road",
    "dog": "a dog, a pet animal",
}
# A label right after one of these names a reference object, not the target.
_SPATIAL = (
    r"next to|near|nearby|beside|behind|in front of|close to|left of|right of|opposite|"
    r"across from|beneath|under|above"
)
_DETERMINER = r"(?:the|a|an|my|your|his|her|our|their|that|this)"


def _label_pattern(label: str) -> str:
    words = [re.escape(w) for w in re.split(r"[\s_]+", label.strip()) if w]
    return r"\b" + r"[\s_-]+".join(words) + r"(?:s|es)?\b"


def _mentions(text: str, labels: Sequence[str]) -> tuple[set[str], dict[str, str], str]:
    """Return the labels named, those named as spatial references, and the text without those."""
    landmarks: dict[str, str] = {}
    residual = text
    for label in labels:
        pattern = _label_pattern(label)
        spatial = re.compile(
            rf"\b({_SPATIAL})\s+(?:{_DETERMINER}\s+)?(?:(?:{ADJECTIVES})\s+){{0,2}}{pattern}",
            re.IGNORECASE,
        )
        hit = spatial.search(residual)
        if hit is not None:
            landmarks[label] = hit.group(1).lower()
            residual = spatial.sub(" ", residual)
    named = {lb for lb in labels if re.search(_label_pattern(lb), residual, re.IGNORECASE)}
    return named, landmarks, residual


def _spoken(label: str) -> str:
    return label.replace("_", " ")


def _article(label: str) -> str:
    return "an" if _spoken(label)[:1].lower() in "aeiou" else "a"


@dataclass(frozen=True)
class Choice:
    """The chosen target class (or none), its visible instances left to right, and why."""

    target: str | None
    objects: tuple[VisibleObject, ...]
    score: float
    named: bool = False
    """The request names the target class (a direct request)."""
    landmark: tuple[str, str] | None = None
    """(label, preposition) of a visible reference object the request placed the target by."""
    pick: Pick = Pick(None)
    """The instance the words pick (an index into ``objects``) and an attribute none has."""

    @property
    def found(self) -> bool:
        """Return whether the target is visible."""
        return bool(self.objects)


class TargetChooser:
    """Choose the requested class among known and visible labels with sentence embeddings."""

    def __init__(self, embedder: Callable[[], SentenceEmbedder], settings: VlmServerSettings):
        self._embedder = embedder
        self._settings = settings
        self._builtin = DEFAULT_DESCRIPTIONS if settings.builtin_descriptions else {}
        self._cache: dict[str, FloatArray] = {}
        self._lock = threading.Lock()
        self._embedding = threading.Lock()
        """Held while missing labels are embedded, so they are embedded once."""

    def _phrases(self, label: str) -> list[str]:
        spoken = _spoken(label)
        phrases = [spoken]
        for description in (
            self._builtin.get(label, ""),
            self._settings.descriptions.get(label, ""),
        ):
            if description.strip():
                phrases.append(f"{spoken}: {description.strip()}")
                phrases += [p.strip() for p in re.split(r"[;,]", description) if p.strip()]
        return phrases

    def class_embeddings(self, labels: Sequence[str]) -> dict[str, FloatArray]:
        """Return each label's phrase embeddings (rows), computing and caching missing ones.

        A request that comes while the warm-up embeds the labels waits for its result rather
        than embedding them all again beside it: on a loaded machine the two computations
        slowed each other down until the first request outlived the client's timeout. The
        wait is bounded by that computation (pure numpy, no I/O).
        """
        with self._lock:
            cached = {lb: self._cache[lb] for lb in labels if lb in self._cache}
        if len(cached) == len(set(labels)):
            return cached
        with self._embedding:
            with self._lock:
                missing = [lb for lb in dict.fromkeys(labels) if lb not in self._cache]
            if missing:
                phrases = [self._phrases(lb) for lb in missing]
                flat = self._embedder().encode([p for ps in phrases for p in ps])
                start = 0
                with self._lock:
                    for label, ps in zip(missing, phrases, strict=True):
                        self._cache[label] = flat[start : start + len(ps)]
                        start += len(ps)
        with self._lock:
            return {lb: self._cache[lb] for lb in labels}

    def _scores(self, text: str, labels: Sequence[str]) -> dict[str, float]:
        query = self._embedder().encode([text])[0]
        embeddings = self.class_embeddings(labels)
        return {lb: float((embeddings[lb] @ query).max()) for lb in labels}

    def _best(self, text: str, candidates: Sequence[str], named: set[str]) -> tuple[str, float]:
        scores = self._scores(text, candidates)
        for label in named & set(scores):
            scores[label] += self._settings.word_match_bonus
        label = max(scores, key=lambda lb: scores[lb])
        return label, scores[label]

    def warm_up(self, visible: Sequence[str]) -> None:
        """Load the model and embed the known labels and ``visible`` ones (logged if it fails)."""
        try:
            self.class_embeddings(self._labels([lb for lb in visible if lb.strip()]))
        except Exception:
            log.exception("warming up the target chooser failed; requests will try again")

    def _labels(self, visible: Sequence[str]) -> list[str]:
        """Return the labels a request is matched against: the known ones, then ``visible``."""
        return list(dict.fromkeys([*self._builtin, *self._settings.descriptions, *visible]))

    def choose(self, text: str, visible: Sequence[VisibleObject], *, width: int) -> Choice:
        """Pick the target class for ``text`` among the known and visible labels, and the
        instance its words pick (``width``: of the frame, for "in the middle")."""
        visible_labels = list(dict.fromkeys(o.label for o in visible if o.label.strip()))
        labels = self._labels(visible_labels)
        named, landmarks, residual = _mentions(text, labels)
        threshold = self._settings.match_threshold
        best_label: str | None = None
        best_score = -math.inf
        # Landmark reading first: the target is what remains once the references are cut out.
        candidates = [lb for lb in labels if lb not in landmarks or lb in named]
        if landmarks and candidates and residual.strip(" .,!?"):
            label, score = self._best(residual, candidates, named)
            if score >= threshold:
                best_label, best_score = label, score
            else:
                best_score = score
        if best_label is None:
            # Nothing else fits: a label named after "next to" was the target after all.
            named |= set(landmarks)
            landmarks = {}
            label, score = self._best(text, labels, named)
            best_score = max(best_score, score)
            if score >= threshold:
                best_label = label
        if best_label is None:
            return Choice(None, (), best_score)
        instances = in_image_order([o for o in visible if o.label == best_label])
        visible_landmarks = [(lb, prep) for lb, prep in landmarks.items() if lb in visible_labels]
        landmark = visible_landmarks[0] if visible_landmarks else None
        reference = (
            max((o for o in visible if o.label == landmark[0]), key=lambda o: o.pixel_count)
            if landmark is not None
            else None
        )
        return Choice(
            best_label,
            instances,
            best_score,
            named=best_label in named,
            landmark=landmark,
            pick=pick(
                residual if landmark is not None else text,
                instances,
                landmark=reference,
                relation=landmark[1] if landmark is not None else "",
                width=width,
            ),
        )

    def choose_option(self, text: str, options: Sequence[str]) -> tuple[int | None, float]:
        """Return the option ``text`` refers to (None below the threshold) and its score.

        An option is scored like a class: its own words and, when it names a known class,
        that class's phrases; a request naming that class as a word gets the bonus.
        """
        query = self._embedder().encode([text])[0]
        own = self._embedder().encode(list(options))
        known = self._labels([])
        embeddings = self.class_embeddings(known)
        named, _, _ = _mentions(text, known)
        scores = []
        for k, option in enumerate(options):
            classes = [lb for lb in known if re.search(_label_pattern(lb), option, re.I)]
            score = float(own[k] @ query)
            for label in classes:
                score = max(score, float((embeddings[label] @ query).max()))
            if named & set(classes):
                score += self._settings.word_match_bonus
            scores.append(score)
        best = max(range(len(options)), key=lambda k: scores[k])
        score = scores[best]
        return (best if score >= self._settings.match_threshold else None), score
