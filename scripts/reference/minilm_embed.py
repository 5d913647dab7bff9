"""Reference sentence embeddings of all-MiniLM-L6-v2, computed independently of the Rust code
for its parity test (model/tests/minilm_parity.rs): numpy only, in float64.

- Weights: parses model.safetensors itself (8-byte little-endian header length, JSON header,
  raw little-endian data).
- Tokens: its own BERT tokenizer built from vocab.txt (not tokenizer.json, which the Rust side
  reads through HF `tokenizers`): clean text, spaces around CJK characters, lowercase, strip
  accents (NFD, drop combining marks), split on whitespace and punctuation, then greedy
  longest-match-first WordPiece with the "##" prefix; [CLS] pieces [SEP], truncated to 256
  tokens as sentence-transformers does with max_seq_length 256.
- Forward: BERT post-LN encoder (config.json), exact-erf GELU, mean pooling over the tokens,
  L2 normalisation.

usage: python minilm_embed.py MODEL_DIR SENTENCES.json OUT.json
SENTENCES.json: a JSON list of strings. OUT.json: [{"ids": [...], "embedding": [...]}, ...].
"""
import json
import math
import struct
import sys
import unicodedata

import numpy as np

MAX_TOKENS = 256
MAX_CHARS_PER_WORD = 100


def read_safetensors(path):
    with open(path, "rb") as f:
        raw = f.read()
    (n,) = struct.unpack("<Q", raw[:8])
    header = json.loads(raw[8:8 + n])
    base = 8 + n
    out = {}
    for name, info in header.items():
        if name == "__metadata__":
            continue
        start, end = info["data_offsets"]
        dtype = {"F32": "<f4", "I64": "<i8"}[info["dtype"]]
        arr = np.frombuffer(raw[base + start:base + end], dtype=dtype).reshape(info["shape"])
        out[name] = arr.astype(np.float64) if info["dtype"] == "F32" else arr
    return out


def is_whitespace(ch):
    return ch in " \t\n\r" or unicodedata.category(ch) == "Zs"


def is_control(ch):
    if ch in "\t\n\r":
        return False
    return unicodedata.category(ch).startswith("C")


def is_punctuation(ch):
    cp = ord(ch)
    if 33 <= cp <= 47 or 58 <= cp <= 64 or 91 <= cp <= 96 or 123 <= cp <= 126:
        return True
    return unicodedata.category(ch).startswith("P")


def is_cjk(cp):
    return any(lo <= cp <= hi for lo, hi in [
        (0x4E00, 0x9FFF), (0x3400, 0x4DBF), (0x20000, 0x2A6DF), (0x2A700, 0x2B73F),
        (0x2B740, 0x2B81F), (0x2B820, 0x2CEAF), (0xF900, 0xFAFF), (0x2F800, 0x2FA1F)])


def basic_tokenize(text):
    cleaned = []
    for ch in text:
        cp = ord(ch)
        if cp == 0 or cp == 0xFFFD or is_control(ch):
            continue
        if is_whitespace(ch):
            cleaned.append(" ")
        elif is_cjk(cp):
            cleaned.append(f" {ch} ")
        else:
            cleaned.append(ch)
    text = "".join(cleaned).lower()
    text = "".join(c for c in unicodedata.normalize("NFD", text) if unicodedata.category(c) != "Mn")
    words = []
    for word in text.split():
        current = ""
        for ch in word:
            if is_punctuation(ch):
                if current:
                    words.append(current)
                    current = ""
                words.append(ch)
            else:
                current += ch
        if current:
            words.append(current)
    return words


def wordpiece(word, vocab):
    if len(word) > MAX_CHARS_PER_WORD:
        return ["[UNK]"]
    pieces = []
    start = 0
    while start < len(word):
        end = len(word)
        found = None
        while start < end:
            piece = word[start:end] if start == 0 else "##" + word[start:end]
            if piece in vocab:
                found = piece
                break
            end -= 1
        if found is None:
            return ["[UNK]"]
        pieces.append(found)
        start = end
    return pieces


def tokenize(sentence, vocab):
    pieces = [p for w in basic_tokenize(sentence) for p in wordpiece(w, vocab)]
    pieces = pieces[:MAX_TOKENS - 2]
    return [vocab["[CLS]"]] + [vocab[p] for p in pieces] + [vocab["[SEP]"]]


def layer_norm(x, gamma, beta, eps):
    mean = x.mean(axis=-1, keepdims=True)
    var = ((x - mean) ** 2).mean(axis=-1, keepdims=True)
    return (x - mean) / np.sqrt(var + eps) * gamma + beta


_erf = np.frompyfunc(math.erf, 1, 1)


def gelu(x):
    return 0.5 * x * (1.0 + _erf(x / math.sqrt(2.0)).astype(np.float64))


def embed(ids, w, cfg):
    h = cfg["hidden_size"]
    heads = cfg["num_attention_heads"]
    dh = h // heads
    eps = cfg["layer_norm_eps"]
    n = len(ids)

    def dense(x, name):
        return x @ w[name + ".weight"].T + w[name + ".bias"]

    x = (w["embeddings.word_embeddings.weight"][ids]
         + w["embeddings.position_embeddings.weight"][:n]
         + w["embeddings.token_type_embeddings.weight"][0])
    x = layer_norm(x, w["embeddings.LayerNorm.weight"], w["embeddings.LayerNorm.bias"], eps)
    for i in range(cfg["num_hidden_layers"]):
        p = f"encoder.layer.{i}"
        q = dense(x, p + ".attention.self.query").reshape(n, heads, dh).transpose(1, 0, 2)
        k = dense(x, p + ".attention.self.key").reshape(n, heads, dh).transpose(1, 0, 2)
        v = dense(x, p + ".attention.self.value").reshape(n, heads, dh).transpose(1, 0, 2)
        s = q @ k.transpose(0, 2, 1) / math.sqrt(dh)
        s = np.exp(s - s.max(axis=-1, keepdims=True))
        s /= s.sum(axis=-1, keepdims=True)
        ctx = (s @ v).transpose(1, 0, 2).reshape(n, h)
        a = layer_norm(dense(ctx, p + ".attention.output.dense") + x,
                       w[p + ".attention.output.LayerNorm.weight"],
                       w[p + ".attention.output.LayerNorm.bias"], eps)
        f = dense(gelu(dense(a, p + ".intermediate.dense")), p + ".output.dense")
        x = layer_norm(f + a, w[p + ".output.LayerNorm.weight"],
                       w[p + ".output.LayerNorm.bias"], eps)
    mean = x.mean(axis=0)
    return mean / max(np.linalg.norm(mean), 1e-12)


def main():
    if len(sys.argv) != 4:
        sys.exit(__doc__)
    model_dir, sentences_path, out_path = sys.argv[1:]
    with open(f"{model_dir}/config.json") as f:
        cfg = json.load(f)
    assert cfg["hidden_act"] == "gelu", cfg["hidden_act"]
    with open(f"{model_dir}/vocab.txt", encoding="utf-8") as f:
        vocab = {line.rstrip("\n"): i for i, line in enumerate(f)}
    w = read_safetensors(f"{model_dir}/model.safetensors")
    with open(sentences_path, encoding="utf-8") as f:
        sentences = json.load(f)
    out = []
    for s in sentences:
        ids = tokenize(s, vocab)
        out.append({"ids": ids, "embedding": embed(np.array(ids), w, cfg).tolist()})
    with open(out_path, "w") as f:
        json.dump(out, f)


if __name__ == "__main__":
    main()
