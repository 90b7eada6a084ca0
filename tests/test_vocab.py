"""The shared words live once (dbfly.vocab): the world writes them, the labels, prompts, data and
metrics read them, and the tiny tokenizer learns exactly the landmark phrases the world writes."""
import numpy as np

from dbfly import vocab
from dbfly.sim.layout import make_world
from dbfly.sim.world import COLOURS, OBJECT_CATEGORIES, STYLES


def test_the_world_names_its_colours_and_categories_as_the_vocabulary():
    assert tuple(COLOURS) == vocab.COLOUR_NAMES
    assert tuple(OBJECT_CATEGORIES) == vocab.CATEGORY_NAMES


def test_every_landmark_phrase_the_world_writes_is_in_the_vocabulary():
    seen: dict[str, set] = {}
    g = np.linspace(-120.0, 120.0, 25)
    for style in STYLES:
        world = make_world(style, np.random.default_rng(7))
        seen[style] = {world.landmark_near(np.array([x, y])) for x in g for y in g}
    phrases = set().union(*seen.values())
    assert phrases <= set(vocab.LANDMARK_PHRASES)
    assert vocab.QUAY in seen["waterfront"] and vocab.POND in seen["park"]
    assert len(vocab.LANDMARK_PHRASES) == len(set(vocab.LANDMARK_PHRASES))


def test_the_tiny_tokenizer_corpus_has_the_worlds_landmark_phrases_and_no_others():
    from dbfly.model.tiny import build_corpus

    text = "\n".join(build_corpus(0, n_answers=0))
    assert all(p in text for p in vocab.LANDMARK_PHRASES)
    assert "by the river" not in text and "in the parking lot" not in text


def test_one_meaning_of_all():
    assert vocab.resolve_splits("all") == ["test", "unobject", "unscene"] == list(vocab.EVAL_SPLITS)
    assert vocab.resolve_splits("train, test") == ["train", "test"]
    from dbfly.data import episode
    from dbfly.evaluation import metrics

    assert episode.SPLITS is vocab.SPLITS and metrics.EVAL_SPLITS is vocab.EVAL_SPLITS
    assert metrics.END_REASONS is vocab.END_REASONS and episode.DIRECTIONS is vocab.DIRECTIONS
