"""The decision engine on causal LMs other than Llama: the same exactness against plain passes.

"Any Hugging Face causal LM" loads as the agent, so the engine's cache reuse and its tree mask
must reproduce what each architecture's own forward pass computes: absolute position
embeddings (GPT-2, OPT), parallel blocks (GPT-NeoX, Phi), and sliding-window attention in every
layer (Mistral) or in some (Qwen2, Gemma 2), where a plain pass reads only the last
``sliding_window`` tokens. The windows here (16 tokens) are far shorter than the prompts, so
every step reaches them. Tiny models built from configs share the tokenizer of tests/lm_fixtures.
Saved as model folders, they load with the tokenizer saved beside them.
"""

from __future__ import annotations

import json
import re

import pytest

torch = pytest.importorskip("torch")

from core.errors import LangNavError  # noqa: E402
from core.policy.attention import AttentionLayout  # noqa: E402
from core.policy.checkpoint import CheckpointError  # noqa: E402
from core.policy.engine import DecisionEngine  # noqa: E402
from core.policy.lm import load_lm_policy  # noqa: E402
from tests import lm_fixtures  # noqa: E402
from tests.policy.test_engine import ANSWERS, TOLERANCE, episode_prompts, plain_greedy, plain_logp  # noqa: E402

WINDOW = 16
LAYERS = dict(hidden_size=32, intermediate_size=64, num_hidden_layers=2, num_attention_heads=4, num_key_value_heads=2,
              max_position_embeddings=4096)


def _ids() -> dict:
    tokenizer = lm_fixtures.tokenizer()
    return dict(vocab_size=len(tokenizer), bos_token_id=tokenizer.bos_token_id, eos_token_id=tokenizer.eos_token_id,
                pad_token_id=tokenizer.pad_token_id)


def _build(name: str):
    import transformers as tf

    ids = _ids()
    configs = {
        "gpt2": lambda: tf.GPT2LMHeadModel(tf.GPT2Config(n_layer=2, n_embd=32, n_head=4, n_positions=4096, **ids)),
        "opt": lambda: tf.OPTForCausalLM(tf.OPTConfig(hidden_size=32, ffn_dim=64, num_hidden_layers=2, num_attention_heads=4,
                                                      max_position_embeddings=4096, word_embed_proj_dim=32, **ids)),
        "gpt_neox": lambda: tf.GPTNeoXForCausalLM(tf.GPTNeoXConfig(hidden_size=32, intermediate_size=64, num_hidden_layers=2,
                                                                   num_attention_heads=4, max_position_embeddings=4096, **ids)),
        "phi": lambda: tf.PhiForCausalLM(tf.PhiConfig(hidden_size=32, intermediate_size=64, num_hidden_layers=2,
                                                      num_attention_heads=4, max_position_embeddings=4096, **ids)),
        "mistral, every layer sliding": lambda: tf.MistralForCausalLM(tf.MistralConfig(**LAYERS, sliding_window=WINDOW, **ids)),
        "qwen2, the second layer sliding": lambda: tf.Qwen2ForCausalLM(tf.Qwen2Config(
            **LAYERS, use_sliding_window=True, sliding_window=WINDOW, max_window_layers=1, **ids)),
        "gemma2, alternate layers sliding": lambda: tf.Gemma2ForCausalLM(tf.Gemma2Config(
            **LAYERS, head_dim=8, sliding_window=WINDOW, **ids)),
    }
    torch.manual_seed(0)
    return configs[name]().eval()


ARCHITECTURES = ["gpt2", "opt", "gpt_neox", "phi", "mistral, every layer sliding", "qwen2, the second layer sliding",
                 "gemma2, alternate layers sliding"]


@pytest.mark.parametrize("name", ARCHITECTURES)
def test_scores_and_greedy_text_equal_plain_passes_and_generate(name):
    model, tokenizer = _build(name), lm_fixtures.tokenizer()
    engine = DecisionEngine(model, tokenizer)
    steps = 0
    for run in episode_prompts()[:2]:
        for record in run:  # the prompt grows step by step: each step reuses the cache of the last
            answers = ANSWERS + [record.answer]
            result = engine.evaluate(record.prompt, answers)
            ids = engine.encode_prompt(record.prompt)
            assert len(ids) > 2 * WINDOW
            for answer, (logp, n) in zip(answers, result.logps):
                expected, count = plain_logp(model, engine, ids, answer)
                assert n == count
                assert abs(logp - expected) < TOLERANCE, (name, answer, logp, expected)
            assert result.greedy_text == plain_greedy(model, tokenizer, ids)
            steps += 1
    assert steps >= 4



@pytest.mark.parametrize("seed", [3, 4])
def test_greedy_drafts_stay_inside_a_context_of_absolute_positions(seed):
    """A prompt that leaves exactly the 100 tokens greedy decoding may use: the speculative
    drafts verified after the generated tokens used to run up to 24 positions past a GPT-2's
    position table (IndexError: index out of range); greedy text equals `generate`'s."""
    import transformers as tf

    tokenizer, records = lm_fixtures.tokenizer(), [r for run in episode_prompts()[:3] for r in run]
    longest = max(len(tokenizer(r.prompt)["input_ids"]) for r in records)
    torch.manual_seed(seed)  # seeds whose untrained model generates long off-option answers from some prompt
    model = tf.GPT2LMHeadModel(tf.GPT2Config(n_layer=1, n_embd=16, n_head=2, n_positions=longest + 100, **_ids())).eval()
    engine = DecisionEngine(model, tokenizer)
    for record in records:
        ids = engine.encode_prompt(record.prompt)
        result = engine.evaluate(record.prompt, ANSWERS)
        assert result.truncated_tokens == 0
        assert result.greedy_text == plain_greedy(model, tokenizer, ids)


def test_a_sliding_window_layout_is_read_from_the_config():
    assert AttentionLayout.of(_build("gpt2").config) == AttentionLayout()
    assert AttentionLayout.of(_build("mistral, every layer sliding").config) == AttentionLayout(window=WINDOW)
    assert AttentionLayout.of(_build("qwen2, the second layer sliding").config) == AttentionLayout(window=WINDOW, mixed=True)
    from transformers import Qwen2Config

    assert AttentionLayout.of(Qwen2Config(**LAYERS, use_sliding_window=False, sliding_window=WINDOW)) == AttentionLayout()


def test_layers_the_engine_cannot_reproduce_are_refused_naming_the_key():
    from transformers import Llama4TextConfig, MistralConfig, Qwen3NextConfig

    with pytest.raises(LangNavError, match=r"m/config.json: layer_types: 'linear_attention' layers are not supported"):
        AttentionLayout.of(Qwen3NextConfig(num_hidden_layers=4), "m/config.json")
    with pytest.raises(LangNavError, match=r"layer_types: 'chunked_attention' layers are not supported"):
        AttentionLayout.of(Llama4TextConfig(num_hidden_layers=4))
    with pytest.raises(LangNavError, match=r"sliding_window: expected a positive whole number of tokens, got 0"):
        AttentionLayout.of(MistralConfig(**LAYERS, sliding_window=0))


def test_the_engine_refuses_such_a_model_when_it_is_built(tmp_path):
    from transformers import Qwen2Config, Qwen2ForCausalLM

    config = Qwen2Config(**LAYERS, **_ids())
    config.layer_types = ["full_attention", "linear_attention"]
    model = Qwen2ForCausalLM(Qwen2Config(**LAYERS, **_ids()))
    model.config = config
    model.config._name_or_path = str(tmp_path / "hybrid")
    with pytest.raises(LangNavError, match=r"hybrid/config.json: layer_types: 'linear_attention'"):
        DecisionEngine(model, lm_fixtures.tokenizer())



def test_a_model_without_a_position_limit_is_refused_until_one_is_set(tmp_path):
    import copy

    model = lm_fixtures.untrained(seed=0)
    model.config.__dict__["max_position_embeddings"] = None  # as a config without the key reads (RWKV-like, MPT)
    model.config._name_or_path = str(tmp_path / "unbounded")
    tokenizer = copy.deepcopy(lm_fixtures.tokenizer())
    tokenizer.model_max_length = int(1e30)  # transformers' "not set"
    with pytest.raises(LangNavError, match=r"unbounded/config.json: cannot tell the model's context length: it has no "
                                           r"max_position_embeddings, n_positions or max_sequence_length, nor does "
                                           r"tokenizer_config.json give a model_max_length: set one"):
        DecisionEngine(model, tokenizer)
    tokenizer.model_max_length = 2048  # what it was trained for, as the message asks
    assert DecisionEngine(model, tokenizer).context == 2048


def test_alibi_and_recurrent_models_are_refused_naming_why(tmp_path):
    from transformers import BloomConfig, BloomForCausalLM, FalconConfig, MptConfig, RwkvConfig

    model = BloomForCausalLM(BloomConfig(hidden_size=32, n_layer=2, n_head=4, **_ids())).eval()
    model.config._name_or_path = str(tmp_path / "bloom")
    with pytest.raises(LangNavError, match=r"bloom/config.json: model_type: ALiBi position biases are not supported"):
        DecisionEngine(model, lm_fixtures.tokenizer())  # a 4-D mask crashed its forward pass ("too many values to unpack")
    with pytest.raises(LangNavError, match=r"config.json: alibi: ALiBi position biases"):
        AttentionLayout.of(FalconConfig(alibi=True))
    with pytest.raises(LangNavError, match=r"config.json: attn_config.alibi: ALiBi position biases"):
        AttentionLayout.of(MptConfig())
    with pytest.raises(LangNavError, match=r"config.json: model_type: 'rwkv' is a recurrent model"):
        AttentionLayout.of(RwkvConfig())


PROMPT = "### Trajectory:\nStep 1:\n\nTo your back is, \na kitchen with a sofa\n\nYou chose:\n"


@pytest.mark.parametrize("name", ["qwen2", "gpt2"])
def test_a_model_reads_the_tokenizer_json_saved_beside_it(name, tmp_path):
    """A Qwen2 model saved with a generic tokenizer.json: AutoTokenizer would load Qwen2's own
    tokenizer class instead, which splits text by Qwen's rules (other ids) and adds a token."""
    root = lm_fixtures.save_other_architecture(name, tmp_path / name)
    policy = load_lm_policy(root)
    ours = lm_fixtures.tokenizer()
    assert len(policy.tokenizer) == len(ours)
    assert policy.tokenizer(PROMPT)["input_ids"] == ours(PROMPT)["input_ids"]


def _gpt_neo(attention_types):
    import transformers as tf

    torch.manual_seed(0)
    return tf.GPTNeoForCausalLM(tf.GPTNeoConfig(hidden_size=32, num_layers=2, num_heads=4, max_position_embeddings=4096,
                                                attention_types=attention_types, window_size=WINDOW, **_ids())).eval()


def test_gpt_neo_s_global_layers_equal_plain_passes_and_its_local_layers_are_refused(tmp_path):
    """GPT-Neo masks inside the model, from a causal buffer indexed by sequence position: global
    layers agree with the engine's tree, but a local layer's window, counted along the flattened
    options, shifted for every trie node after the first path: scores differed from a plain pass
    by 0.02 with nothing said."""
    model, tokenizer = _gpt_neo([[["global"], 2]]), lm_fixtures.tokenizer()
    engine = DecisionEngine(model, tokenizer)
    record = episode_prompts()[0][-1]
    answers = ANSWERS + [record.answer]
    ids = engine.encode_prompt(record.prompt)
    for answer, (logp, _) in zip(answers, engine.evaluate(record.prompt, answers).logps):
        assert abs(logp - plain_logp(model, engine, ids, answer)[0]) < TOLERANCE
    _gpt_neo([[["global", "local"], 1]]).save_pretrained(tmp_path / "neo")
    tokenizer.save_pretrained(tmp_path / "neo")
    with pytest.raises(LangNavError, match=r"neo/config.json: attention_types: GPT-Neo's 'local' layers are not supported"):
        load_lm_policy(tmp_path / "neo")


def test_a_tokenizer_without_an_end_of_sequence_token_is_refused_naming_the_key(tmp_path):
    root = lm_fixtures.save_other_architecture("gpt2", tmp_path / "gpt2")
    config = json.loads((root / "tokenizer_config.json").read_text())
    (root / "tokenizer_config.json").write_text(json.dumps({k: v for k, v in config.items() if k != "eos_token"}))
    with pytest.raises(CheckpointError, match=r"gpt2/tokenizer_config.json: key 'eos_token': the tokenizer defines no "
                                              r"end-of-sequence token"):
        load_lm_policy(root)


def test_a_tokenizer_json_saved_alone_is_refused_saying_which_file_to_write_and_with_what(tmp_path):
    """A tokenizer.json saved by the tokenizers library (``Tokenizer.save``), with no
    tokenizer_config.json: the error named a file that does not exist and asked to edit it."""
    root = lm_fixtures.save_trained(tmp_path / "llama")
    for name in ("tokenizer_config.json", "special_tokens_map.json"):
        (root / name).unlink(missing_ok=True)
    eos = lm_fixtures.tokenizer().eos_token
    with pytest.raises(CheckpointError, match=r"llama/tokenizer_config.json: key 'eos_token': .*there is no "
                                              r"tokenizer_config.json: write one naming one of its tokens \(its special "
                                              rf"tokens: .*{re.escape(eos)}.*\), e.g. {{\"eos_token\": \"{re.escape(eos)}\"}}"):
        load_lm_policy(root)
