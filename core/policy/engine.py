"""The KV-cached decision engine: scores every option and greedy-decodes, reusing computation.

Reuse, all exact (the same token ids go through the same model; only work is skipped):

* **shared prefix across steps and re-decisions**: the engine keeps the key/value cache of the
  last prompt it read. A new prompt is tokenised in full, compared token by token with the cached
  ids, the cache is cropped to the first differing token, and only the rest is computed. Within
  an episode the prompt only grows, so each step computes just its new tokens; a re-decision
  after a caption edit at step t recomputes from the first changed token.
* **candidates in one batched pass**: the options' continuations (answer tokens + end of
  sequence) form a token trie; the prompt's new tokens and all trie nodes go through the model
  in *one* forward pass, each node attending to the prompt and its own ancestors only (a tree
  attention mask with explicit positions), so shared answer prefixes are computed once.
* **greedy decoding mostly for free**: greedy decoding follows the argmax; while the argmax stays
  on the trie, its logits are already known. When it leaves every option (an unmatched answer)
  the engine decodes speculatively from the cache: it drafts the tokens that follow the latest
  occurrence of the text just generated in the prompt (prompt-lookup decoding; answers mostly
  copy prompt lines) and verifies the whole draft in one forward pass, keeping the longest
  prefix that greedy decoding itself would have produced — the same text, fewer passes.

Context overflow rule (visible, never silent): when prompt + reserve (the longest option, or
``max_new_tokens`` for greedy decoding, whichever is larger) exceeds the model's context, the
oldest trajectory tokens are dropped — the tokens up to and including the ``### Trajectory:\\n``
the template wrote after the instruction (head and instruction, `core.prompting.template.head_length`:
an instruction holding that text does not move it) are kept, then the most recent tokens that fit. The number dropped is reported
as ``truncated_tokens`` in every `Decision`. If even the head does not fit, `ContextError`.

Memory rule: a pass whose cache would hold more tokens than the load-time memory check counted
(`core.policy.precision.KV_TOKENS`, at most the context) is first checked against the memory free
(`core.policy.precision.prompt_memory_problem`); one that would not fit is a `PromptMemoryError`.

Sliding-window attention (Mistral; some layers of Qwen2 or Gemma 2) is kept by the masks, not by
the cache: `core.policy.attention.AttentionLayout` keeps every token cached so the cache can be
cropped back, and applies each layer type's window to the tree mask as a plain pass would.

Scores equal those of plain full-sequence forward passes (tests check 1e-4, for Llama and the
other architectures of tests/policy/test_architectures.py).
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, field
from typing import Any, Sequence

from core.errors import LangNavError
from core.policy.attention import AttentionLayout
from core.policy.device import model_device
from core.policy.tokens import appended_specials, prompt_ids
from core.prompting.template import ANSWER_TAIL, head_length
DRAFT_TOKENS = 24  # longest draft verified in one pass (captions are shorter)
NGRAM = 6  # longest answer n-gram a draft is looked up by
ANSWER_NGRAMS_MAX = 50_000  # n-gram index of earlier off-option answers, cleared when it grows past this


class ContextError(LangNavError):
    """A prompt that cannot fit the model's context even after truncation."""


class PromptMemoryError(LangNavError):
    """A prompt longer than the load-time memory check counted whose pass would not fit in the
    memory free now (`core.policy.precision.prompt_memory_problem`): refused before the pass,
    rather than the process being killed in it."""


@dataclass
class _Trie:
    """Continuations as a token trie. Node ``i`` has ``tokens[i]``, ``parents[i]`` (-1 = the prompt)
    and ``depths[i]`` (1 = first answer token). ``paths[k]`` lists the nodes of continuation k."""

    tokens: list[int] = field(default_factory=list)
    parents: list[int] = field(default_factory=list)
    depths: list[int] = field(default_factory=list)
    children: list[dict[int, int]] = field(default_factory=list)
    root: dict[int, int] = field(default_factory=dict)
    paths: list[list[int]] = field(default_factory=list)

    def add(self, ids: Sequence[int]) -> None:
        level, parent, path = self.root, -1, []
        for depth, token in enumerate(ids, start=1):
            if token not in level:
                level[token] = len(self.tokens)
                self.tokens.append(token)
                self.parents.append(parent)
                self.depths.append(depth)
                self.children.append({})
            parent = level[token]
            path.append(parent)
            level = self.children[parent]
        self.paths.append(path)


@dataclass(frozen=True)
class EngineResult:
    """Raw result of one evaluation: per answer (sum log p, n tokens), the greedy text, how many
    prompt tokens were read, how many were dropped, how many were computed (not reused), and how
    many answer-trie nodes went through the same pass (the distinct proper prefixes of the
    answers' continuations: the positions whose next-token logits scoring needs), and per answer
    the first of its tokens whose logit the model masks (-inf: log p is -inf, the answer's
    probability exactly 0), or None (``masked``)."""

    logps: list[tuple[float, int]]
    greedy_text: str
    prompt_tokens: int
    truncated_tokens: int
    computed_tokens: int
    trie_nodes: int
    masked: tuple[int | None, ...] = ()


class DecisionEngine:
    """Scores answers and greedy-decodes for one (model, tokenizer) pair, keeping one KV cache.

    Not thread-safe: one engine serves one caller at a time (the studio puts model work on one
    queue). ``model`` is any Hugging Face causal LM in eval mode; ``tokenizer`` its tokenizer,
    which must define an end-of-sequence token.
    """

    def __init__(self, model: Any, tokenizer: Any, max_new_tokens: int = 100):
        import torch

        if tokenizer.eos_token_id is None:
            raise LangNavError("the tokenizer defines no end-of-sequence token (eos_token); set one in its tokenizer_config.json")
        self.torch = torch
        self.model = model.eval()
        self.device = model_device(model)  # every input is created there (a GPU's, or the CPU); see _follow_model
        self.tokenizer = tokenizer
        self.eos_id = int(tokenizer.eos_token_id)
        self.stop_ids = stop_tokens(model, self.eos_id)  # where a greedy answer ends, as `generate` ends it
        self.max_new_tokens = max_new_tokens
        self.layout = AttentionLayout.of(model.config, _config_file(model))
        self.context = context_length(model, tokenizer)
        self._ids: list[int] = []
        self._cache: Any = None
        self._last_logits: Any = None
        self._answers: dict[str, list[int]] = {}
        self._tail = self._encode(ANSWER_TAIL)
        self.appended = appended_specials(tokenizer)  # special tokens the tokenizer closes a text with
        self._head_cache: tuple[str, int] = ("", 0)
        self._newline: dict[int, bool] = {}
        self._answer_ngrams: dict[tuple[int, ...], list[int]] = {}  # draft source, never affects results
        self._node_logits: Any = None  # log-probabilities after each trie node of the latest scoring pass
        self._node_row: dict[int, int] = {}  # trie node → its row in _node_logits
        self.last_result: EngineResult | None = None  # the latest evaluation (benchmarks read it)

    # -- tokenisation -------------------------------------------------------------------------

    def _encode(self, text: str, special: bool = False) -> list[int]:
        return list(self.tokenizer(text, add_special_tokens=special, verbose=False)["input_ids"])

    def encode_prompt(self, prompt: str) -> list[int]:
        """The prompt's token ids, with the special tokens the tokenizer writes before a text (e.g.
        BOS) but not those it appends, such as an end-of-sequence token (`core.policy.tokens`)."""
        return prompt_ids(self.tokenizer, [prompt], self.appended)[0]

    def answer_ids(self, answer: str) -> list[int]:
        """Token ids of ``answer`` as it follows a prompt (tokenised after ``You chose:\\n``), plus
        the end-of-sequence token: the continuation whose log-probability scores the option."""
        if answer not in self._answers:
            joint = self._encode(ANSWER_TAIL + answer)
            if joint[: len(self._tail)] == self._tail:
                ids = joint[len(self._tail):]
            else:  # the tokenizer merges across the boundary: fall back to the answer alone
                ids = self._encode(answer)
            self._answers[answer] = ids + [self.eos_id]
        return self._answers[answer]

    # -- the cache ----------------------------------------------------------------------------

    def _forward(self, ids: Sequence[int], **kwargs: Any) -> Any:
        torch = self.torch
        tensor = torch.tensor([list(ids)], dtype=torch.long, device=self.device)
        return self.model(input_ids=tensor, cache=self._cache, use_cache=True, **kwargs)

    def _crop(self, length: int) -> None:
        cached = self._cache.get_seq_length() if self._cache is not None else 0
        if cached > length:
            self._cache.crop(-(cached - length))

    def _reuse(self, ids: list[int]) -> int:
        """Crop the cache to the longest prefix it shares with ``ids`` (at most all but the last
        token, whose logits are needed); returns that prefix length."""
        common = 0
        for a, b in zip(self._ids, ids):
            if a != b:
                break
            common += 1
        keep = min(common, len(ids) - 1)
        if self._cache is None or keep == 0:
            self._cache, keep = self.layout.cache(self.model.config), 0
        self._crop(keep)
        self._ids = list(ids[:keep])
        return keep

    def reset(self) -> None:
        """Forget the cached prompt (frees its memory)."""
        self._ids, self._cache, self._last_logits = [], None, None

    # -- evaluation ---------------------------------------------------------------------------

    def fit(self, prompt: str, ids: list[int], reserve: int, reserved_for: str = "") -> tuple[list[int], int]:
        """Apply the overflow rule: (ids that fit with ``reserve`` tokens to spare, dropped count).
        ``reserved_for`` says, in the error, what takes the reserve when it is not the greedy
        answer's budget (e.g. a 100,000-character caption as an option)."""
        budget = self.context - reserve
        if len(ids) <= budget:
            return ids, 0
        head = self._head_length(prompt)
        if head >= budget:
            cause = (f"{reserve} more are reserved for {reserved_for}" if reserved_for
                     else f"{reserve} more are reserved for the answer")
            raise ContextError(
                f"prompt of {len(ids)} tokens does not fit the model's context of {self.context} tokens: the head and "
                f"instruction alone take {head} and {cause} ({head + reserve} > {self.context}); use a model with a "
                f"longer context or {'a shorter caption' if reserved_for else 'shorter instructions'}"
            )
        dropped = len(ids) - budget
        return ids[:head] + ids[head + dropped:], dropped

    def _head_length(self, prompt: str) -> int:
        head = prompt[: head_length(prompt)]
        if self._head_cache[0] != head:
            self._head_cache = (head, len(self.encode_prompt(head)) if head else 0)
        return self._head_cache[1]

    def evaluate(self, prompt: str, answers: Sequence[str], greedy: bool = True) -> EngineResult:
        """Sum log p(answer + EOS | prompt) for every answer, and the greedy text (if ``greedy``).
        If anything fails midway the cache is dropped, so it never disagrees with its ids."""
        try:
            return self._evaluate(prompt, answers, greedy)
        except BaseException:
            self.reset()
            raise

    def _follow_model(self) -> None:
        """Create inputs where the model's weights are now: a model moved (``model.to("cuda")``)
        after this engine was built is followed, and the cache, left on the old device, dropped."""
        device = model_device(self.model)
        if device != self.device:
            self.reset()
            self.device = device

    def _evaluate(self, prompt: str, answers: Sequence[str], greedy: bool) -> EngineResult:
        if not answers:
            raise LangNavError("nothing to score: a decision needs at least one answer")
        self._follow_model()
        unique = list(dict.fromkeys(answers))
        continuations = [self.answer_ids(a) for a in unique]
        ids, dropped = self.fit(prompt, self.encode_prompt(prompt), *self._reserve(unique, continuations, greedy))
        keep = self._reuse(ids)
        trie = _Trie()
        for c in continuations:
            trie.add(c)
        self._check_memory(ids, keep, len(trie.tokens))
        node_logp = self._score_trie(trie, ids, keep)
        computed = len(ids) - keep
        sums = {a: (sum(node_logp[n] for n in path), len(path)) for a, path in zip(unique, trie.paths)}
        masked = {a: next((trie.tokens[n] for n in path if node_logp[n] == float("-inf")), None)
                  for a, path in zip(unique, trie.paths)}
        text = self._greedy(trie, len(ids)) if greedy else ""
        inner = len(self._node_row)  # the trie nodes `_score_trie` computed logits for
        self.last_result = EngineResult([sums[a] for a in answers], text, len(ids), dropped, computed, inner,
                                        tuple(masked[a] for a in answers))
        return self.last_result

    @functools.cached_property
    def _counted(self) -> Any:
        """What the load-time memory check counts for this model (`core.policy.precision.model_kv_cache`),
        read at the first decision rather than at every one (the model's shape and precision are fixed)."""
        from core.policy.precision import model_kv_cache

        return model_kv_cache(self.model)

    def _check_memory(self, ids: list[int], keep: int, nodes: int) -> None:
        """A `PromptMemoryError` when the scoring pass over ``ids`` (``keep`` of them cached) and
        ``nodes`` trie nodes leaves more tokens in the cache than the load-time check counted and
        would not fit in the memory free now; the greedy answer's few tokens after it are not counted."""
        from core.policy.precision import prompt_memory_problem

        problem = prompt_memory_problem(self.model, len(ids) + nodes, len(ids) - keep + nodes, self._counted)
        if problem:
            raise PromptMemoryError(f"prompt of {len(ids)} tokens: {problem}")

    def _reserve(self, answers: list[str], continuations: list[list[int]], greedy: bool) -> tuple[int, str]:
        """(tokens kept free after the prompt, what takes them when it is an option rather than the
        greedy answer's budget): the longest option's length, or the generation budget if longer."""
        budget = self.max_new_tokens if greedy else 0
        longest = max(range(len(answers)), key=lambda i: len(continuations[i]))
        if len(continuations[longest]) <= budget:
            return budget, ""
        option = answers[longest]
        shown = f"{option[:40]!r}…" if len(option) > 40 else repr(option)
        return len(continuations[longest]), f"the longest option, the caption {shown} ({len(continuations[longest])} tokens)"

    def _score_trie(self, trie: _Trie, ids: list[int], keep: int) -> list[float]:
        """One forward pass over the prompt's uncached tokens ``ids[keep:]`` followed by the trie's
        inner nodes: prompt tokens attend causally, each node to the whole prompt and its own
        ancestors (positions = prompt length + depth − 1). Returns log p of every node's token;
        leaves the cache holding exactly ``ids`` and stores the logits greedy decoding needs."""
        torch = self.torch
        inner = [i for i, kids in enumerate(trie.children) if kids]  # nodes whose next-token logits we need
        row = {node: r for r, node in enumerate(inner)}
        length, new, n = len(ids), len(ids) - keep, len(inner)
        dtype = next(self.model.parameters()).dtype
        low = torch.finfo(dtype).min
        device = self.device
        mask = torch.full((new + n, length + n), low, dtype=dtype, device=device)  # (queries, keys)
        mask[:, :keep] = 0.0
        mask[:new, keep:length] = torch.triu(torch.full((new, new), low, dtype=dtype, device=device), diagonal=1)
        mask[new:, keep:length] = 0.0
        queries, keys = [], []
        for r, node in enumerate(inner):
            ancestor = node
            while ancestor >= 0:
                queries.append(new + r)
                keys.append(length + row[ancestor])
                ancestor = trie.parents[ancestor]
        if queries:  # one indexed write instead of one per (node, ancestor) pair
            mask[torch.tensor(queries, device=device), torch.tensor(keys, device=device)] = 0.0
        positions = torch.tensor(list(range(keep, length)) + [length + trie.depths[node] - 1 for node in inner], device=device)
        key_positions = torch.cat([torch.arange(length, device=device), positions[new:]])
        masks = self.layout.masks(mask, positions, key_positions, low)
        with torch.inference_mode():
            out = self._forward(ids[keep:] + [trie.tokens[node] for node in inner], attention_mask=masks,
                                position_ids=positions[None], logits_to_keep=n + 1)
        self._crop(length)
        self._ids = list(ids)
        logits = out.logits[0].float().cpu()  # (n + 1, vocab): the last prompt token, then the nodes; read here
        self._last_logits = logits[0]
        self._node_logits, self._node_row = torch.log_softmax(logits[1:], dim=-1), row
        first = torch.log_softmax(self._last_logits, dim=-1)
        logps = []
        for node, token in enumerate(trie.tokens):
            parent = trie.parents[node]
            source = first if parent < 0 else self._node_logits[row[parent]]
            logps.append(float(source[token]))
        return logps

    def _greedy(self, trie: _Trie, length: int) -> str:
        """Greedy decoding: along the trie from the known logits; off the trie, speculatively
        (a draft copied from the prompt, verified in one forward pass, see `_verify`).
        Stops at an end token (`stop_tokens`), at a newline (§7 reads the first line only) or after
        ``max_new_tokens``."""
        torch = self.torch
        generated: list[int] = []
        logits, level = self._last_logits, trie.root
        draft: list[int] = []
        rows: Any = None  # logits after each draft token, from the last verification pass
        while len(generated) < self.max_new_tokens:
            token = int(torch.argmax(logits))
            if token in self.stop_ids:
                break
            generated.append(token)
            if self._is_newline(token):
                break
            node = level.get(token)
            if node is not None and node in self._node_row:
                logits, level = self._node_logits[self._node_row[node]], trie.children[node]
                continue
            level = {}
            if draft and draft[0] == token:  # the draft's next token was right: its logits are known
                draft, logits, rows = draft[1:], rows[0], rows[1:]
                continue
            room = self.context - length - len(generated)  # a draft may not run past the context (GPT-2's
            draft = self._draft(generated, length, min(DRAFT_TOKENS, room))  # position table ends there)
            verified = self._verify(generated, length, draft)
            logits, rows = verified[0], verified[1:]
        if not level and generated:  # it left the options: remember it as a draft source
            self._remember(generated + [self.eos_id])
        return self.tokenizer.decode(generated, skip_special_tokens=True)

    def _is_newline(self, token: int) -> bool:
        known = self._newline.get(token)
        if known is None:
            known = self._newline[token] = "\n" in self.tokenizer.decode([token])
        return known

    def _draft(self, generated: list[int], length: int, most: int = DRAFT_TOKENS) -> list[int]:
        """Draft for the next tokens after ``generated``: what followed the longest suffix (≤ 3
        tokens, ≤ 6 for answers) of ``generated`` in the engine's earlier off-option answers (a small model repeats
        the captions it invents) or, failing that, at its latest occurrence in the prompt
        (answers mostly copy prompt lines), up to a newline or ``most`` tokens. A wrong draft only
        costs its share of one forward pass: verification keeps greedy decoding exact."""
        for n in range(min(NGRAM, len(generated)), 0, -1):
            known = self._answer_ngrams.get(tuple(generated[-n:]))
            if known:
                return known[:most]
        prompt = self._ids[:length]
        for n in range(min(3, len(generated)), 0, -1):
            tail = generated[-n:]
            for start in range(length - n - 1, -1, -1):
                if prompt[start:start + n] == tail:
                    return self._line(prompt[start + n:start + n + most])
        return []

    def _line(self, tokens: list[int]) -> list[int]:
        """``tokens`` up to and including the first newline token."""
        for i, token in enumerate(tokens):
            if self._is_newline(token):
                return tokens[: i + 1]
        return tokens

    def _remember(self, answer: list[int]) -> None:
        """Index an off-option greedy answer by its 1- to 6-token n-grams (latest wins), bounded."""
        if len(self._answer_ngrams) > ANSWER_NGRAMS_MAX:
            self._answer_ngrams.clear()
        for i in range(len(answer) - 1):
            for n in range(1, min(NGRAM, i + 1) + 1):
                self._answer_ngrams[tuple(answer[i - n + 1:i + 1])] = answer[i + 1:i + 1 + DRAFT_TOKENS]

    def _verify(self, generated: list[int], length: int, draft: list[int]) -> Any:
        """One forward pass over what the cache lacks of prompt + ``generated``, then ``draft``:
        returns the next-token logits after the last generated token and after each draft token
        (``len(draft) + 1`` rows). The cache then holds prompt + generated + draft; ``_ids`` tracks
        it, and the next call (or the next evaluation) crops whatever the draft got wrong."""
        held = self._ids[length:]
        common = 0
        for a, b in zip(held, generated):
            if a != b:
                break
            common += 1
        keep = min(common, len(generated) - 1)  # the last generated token's logits are needed
        self._crop(length + keep)
        feed = generated[keep:] + draft
        with self.torch.inference_mode():
            out = self._forward(feed, logits_to_keep=len(draft) + 1)
        self._ids = self._ids[:length] + list(generated) + list(draft)
        return out.logits[0].float().cpu()


def _config_file(model: Any) -> str:
    """Where the model's config came from, for error messages."""
    source = getattr(model.config, "_name_or_path", "") or ""
    return f"{source}/config.json" if source else "config.json"


def stop_tokens(model: Any, eos_id: int) -> frozenset[int]:
    """The tokens a greedy answer ends at: the tokenizer's end-of-sequence token ``eos_id`` and
    those the model's generation config names (``eos_token_id``, an id or a list: an instruct
    model's end of turn and end of text), where HF ``generate`` stops too. A scored answer always
    ends with ``eos_id``."""
    named = getattr(getattr(model, "generation_config", None), "eos_token_id", None)
    named = [named] if isinstance(named, int) else list(named or ())
    return frozenset([eos_id, *(int(token) for token in named if isinstance(token, int))])


def context_length(model: Any, tokenizer: Any) -> int:
    """The model's context in tokens: ``max_position_embeddings`` (or ``n_positions``), else the
    tokenizer's ``model_max_length`` when that is a real number."""
    config = model.config
    for name in ("max_position_embeddings", "n_positions", "max_sequence_length"):
        value = getattr(config, name, None)
        if isinstance(value, int) and value > 0:
            return value
    limit = getattr(tokenizer, "model_max_length", None)
    if isinstance(limit, int) and 0 < limit < 10**9:
        return limit
    raise LangNavError(f"{_config_file(model)}: cannot tell the model's context length: it has no max_position_embeddings, "
                       "n_positions or max_sequence_length, nor does tokenizer_config.json give a model_max_length: set one to the length the model was "
                       "trained for, so that prompts are cut by the documented rule instead of running past it")


def log_softmax_sum(logits: Any, targets: Sequence[int]) -> float:
    """Sum of log softmax(logits[i])[targets[i]] (used by tests' plain reference passes)."""
    import torch

    logp = torch.log_softmax(logits.float(), dim=-1)
    return float(sum(logp[i, t] for i, t in enumerate(targets)))


__all__ = ["ContextError", "PromptMemoryError", "DecisionEngine", "EngineResult", "context_length", "log_softmax_sum", "stop_tokens"]
