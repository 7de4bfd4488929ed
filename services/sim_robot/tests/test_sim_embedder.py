"""The numpy all-MiniLM-L6-v2 against published SentenceTransformers outputs and itself."""

from __future__ import annotations

import math
import threading
from concurrent.futures import ThreadPoolExecutor

import numpy as np
import pytest

from sim_robot.core.embedder import SentenceEmbedder, erf, gelu, get_embedder

# First six dimensions of SentenceTransformers("all-MiniLM-L6-v2").encode(...) for these inputs,
# with their token ids, as recorded in the test suite of an R port of sbert (its values were
# produced by the Python reference implementation).
REFERENCE_SENTENCES = [
    "This is an example sentence",
    "Each sentence is converted.",
    "",
    "Café déjà vu — 東京",
]
REFERENCE_IDS = [
    [101, 2023, 2003, 2019, 2742, 6251, 102],
    [101, 2169, 6251, 2003, 4991, 1012, 102],
    [101, 102],
    [101, 7668, 2139, 3900, 24728, 1517, 1879, 1755, 102],
]
REFERENCE_PREFIX = np.array(
    [
        [0.06765693, 0.06349593, 0.04871314, 0.07930495, 0.03744806, 0.00265273],
        [0.07853645, 0.08856265, -0.00209270, -0.00717247, -0.01252624, 0.01881747],
        [-0.11883835, 0.04829856, -0.00254805, -0.01101118, 0.05195070, 0.01029179],
        [0.05083271, 0.00967685, 0.09635572, -0.00997369, -0.01987603, 0.01692343],
    ]
)


@pytest.fixture(scope="module")
def embedder() -> SentenceEmbedder:
    return get_embedder()


def test_matches_sentence_transformers_reference(embedder: SentenceEmbedder) -> None:
    ids = [e.ids for e in embedder._tokenizer.encode_batch(REFERENCE_SENTENCES)]
    assert [row[: len(ref)] for row, ref in zip(ids, REFERENCE_IDS, strict=True)] == REFERENCE_IDS
    vectors = embedder.encode(REFERENCE_SENTENCES)
    assert vectors.shape == (4, 384)
    assert vectors.dtype == np.float32
    np.testing.assert_allclose(vectors[:, :6], REFERENCE_PREFIX, atol=2e-6)


def test_reproduces_the_documented_similarity_matrix(embedder: SentenceEmbedder) -> None:
    # sentence-transformers' quickstart (README and docs) prints this matrix for this model.
    v = embedder.encode(
        ["The weather is lovely today.", "It's so sunny outside!", "He drove to the stadium."]
    )
    expected = np.array([[1.0, 0.6660, 0.1046], [0.6660, 1.0, 0.1411], [0.1046, 0.1411, 1.0]])
    np.testing.assert_allclose(v @ v.T, expected, atol=1e-4)


def test_related_pairs_score_high_and_unrelated_low(embedder: SentenceEmbedder) -> None:
    v = embedder.encode(
        [
            "A man is eating food.",
            "A man is eating a piece of bread.",
            "A woman is playing violin.",
            "The new movie is awesome",
        ]
    )
    assert float(v[0] @ v[1]) > 0.7
    assert float(v[0] @ v[2]) < 0.2
    assert float(v[1] @ v[3]) < 0.2


def test_unit_norm_and_determinism(embedder: SentenceEmbedder) -> None:
    texts = ["Reach the person", "I need to send a letter.", "x", ""]
    first = embedder.encode(texts)
    np.testing.assert_allclose(np.linalg.norm(first, axis=1), 1.0, atol=1e-6)
    np.testing.assert_array_equal(first, embedder.encode(texts))


def test_padding_and_batching_do_not_change_an_embedding(embedder: SentenceEmbedder) -> None:
    short = "Reach the mailbox"
    long = "My father is standing next to the red mailbox at the end of the long street today"
    alone = embedder.encode([short])[0]
    padded = embedder.encode([short, long])[0]  # padded to the long sentence's length
    np.testing.assert_allclose(padded, alone, atol=1e-5)
    texts = [f"sentence number {i} about {w}" for i, w in enumerate(["cats", "a bus", "food"] * 5)]
    batched = embedder.encode(texts, batch_size=32)
    singles = np.stack([embedder.encode([t])[0] for t in texts])
    np.testing.assert_allclose(batched, singles, atol=1e-5)
    np.testing.assert_allclose(embedder.encode(texts, batch_size=4), batched, atol=1e-5)


def test_long_text_is_truncated_at_max_seq_length(embedder: SentenceEmbedder) -> None:
    base = " ".join(["word"] * 300)
    assert embedder.max_seq_length == 256
    np.testing.assert_allclose(
        embedder.encode([base + " completely different ending about mailboxes"]),
        embedder.encode([base]),
        atol=1e-6,
    )
    assert embedder.count_tokens(base) == 300


def test_bad_inputs_are_rejected(embedder: SentenceEmbedder) -> None:
    with pytest.raises(TypeError):
        embedder.encode("a single string")
    with pytest.raises(TypeError):
        embedder.encode(["ok", 3])  # type: ignore[list-item]
    with pytest.raises(ValueError):
        embedder.encode(["ok"], batch_size=0)
    assert embedder.encode([]).shape == (0, 384)


def test_erf_and_gelu_match_the_exact_forms() -> None:
    x = np.linspace(-8.0, 8.0, 100_001, dtype=np.float32)
    exact = np.array([math.erf(float(v)) for v in x])
    assert float(np.abs(erf(x) - exact).max()) < 1e-6
    exact_gelu = np.array([0.5 * v * (1.0 + math.erf(v / math.sqrt(2.0))) for v in x.tolist()])
    assert float(np.abs(gelu(x) - exact_gelu).max()) < 1e-5


def test_loads_once_and_encodes_concurrently(embedder: SentenceEmbedder) -> None:
    barrier = threading.Barrier(4)

    def load() -> SentenceEmbedder:
        barrier.wait(timeout=10)
        return get_embedder()

    with ThreadPoolExecutor(4) as pool:
        loaded = list(pool.map(lambda _: load(), range(4)))
        assert all(e is embedder for e in loaded)
        texts = ["Reach the person", "Go to the microwave", "I want to sit", "Find a bus stop"]
        results = list(pool.map(lambda t: embedder.encode([t])[0], texts * 4))
    expected = embedder.encode(texts)
    for i, vector in enumerate(results):
        np.testing.assert_allclose(vector, expected[i % 4], atol=1e-5)
