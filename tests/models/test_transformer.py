"""The encoder-decoder (:mod:`algt.models.transformer`) on its own: shapes, where the positional
encoding goes (queries and keys, never values), no attention mask, and the per-layer outputs that
feed the auxiliary losses."""

import copy

import pytest
import torch

from algt.models.transformer import Transformer, build

DIM, HEADS, TOKENS, QUERIES = 16, 2, 6, 3


@pytest.fixture
def transformer():
    torch.manual_seed(0)
    return Transformer(dim=DIM, nheads=HEADS, enc_layers=2, dec_layers=3, dim_feedforward=32, dropout=0.0).eval()


def _inputs(batch=2, tokens=TOKENS, seed=1):
    g = torch.Generator().manual_seed(seed)
    src = torch.randn(batch, tokens, DIM, generator=g)
    pos = torch.randn(1, tokens, DIM, generator=g)
    queries = torch.randn(batch, QUERIES, DIM, generator=g)
    return src, pos, queries


def _encode(transformer, src, pos):
    memory = src
    for layer in transformer.encoder:
        memory = layer(memory, pos)
    return memory


def test_shapes_and_the_config_builder(transformer):
    src, pos, queries = _inputs()
    assert transformer(src, pos, queries).shape == (1, 2, QUERIES, DIM)
    assert transformer(src, pos, queries, all_layers=True).shape == (3, 2, QUERIES, DIM)
    built = build({"hidden_dim": 24, "nheads": 4, "enc_layers": 1, "dec_layers": 2, "dim_feedforward": 40,
                   "dropout": 0.2})
    assert (len(built.encoder), len(built.decoder)) == (1, 2)
    layer = built.decoder[0]
    assert (layer.self_attn.embed_dim, layer.self_attn.num_heads, layer.linear1.out_features) == (24, 4, 40)
    assert layer.dropout.p == 0.2


def test_encoder_output_depends_on_the_positional_encoding(transformer):
    src, pos, queries = _inputs()
    a = _encode(transformer, src, pos)
    b = _encode(transformer, src, pos + 1.0)
    assert (a - b).abs().max() > 1e-2
    assert (transformer(src, pos, queries) - transformer(src, pos + 1.0, queries)).abs().max() > 1e-2


def test_positional_encoding_goes_to_queries_and_keys_not_values(transformer):
    """With one token every attention weight is 1, so attention returns the value itself: if the
    encoding reached the values, the output would change with it."""
    src, pos, queries = _inputs(tokens=1)
    torch.testing.assert_close(transformer(src, pos, queries), transformer(src, pos + 5.0, queries))


def test_no_attention_mask_and_queries_are_a_set(transformer):
    """Every query attends to every other (no causal mask) and queries carry no position of their
    own: permuting them permutes the output, nothing else."""
    src, pos, queries = _inputs()
    out = transformer(src, pos, queries)[0]
    perm = torch.tensor([2, 0, 1])
    torch.testing.assert_close(transformer(src, pos, queries[:, perm])[0], out[:, perm])
    changed = queries.clone()
    changed[:, 2] += 1.0  # the last query changes: the first one's output changes too
    assert (transformer(src, pos, changed)[0][:, 0] - out[:, 0]).abs().max() > 1e-3
    # the memory is a set of tokens: permuting the tokens with their encodings changes nothing
    tokens = torch.randperm(TOKENS, generator=torch.Generator().manual_seed(3))
    torch.testing.assert_close(transformer(src[:, tokens], pos[:, tokens], queries)[0], out, rtol=1e-5, atol=1e-5)
    # every image of the batch is decoded on its own
    torch.testing.assert_close(transformer(src[1:], pos, queries[1:])[0], out[1:], rtol=1e-5, atol=1e-5)


def test_all_layers_are_each_decoder_layer_through_the_final_norm(transformer):
    """``all_layers`` (the auxiliary losses' input): output i is the decoder cut after layer i."""
    with torch.no_grad():  # a final norm that is not the identity on already normalised tokens
        transformer.decoder_norm.weight.uniform_(0.5, 2.0, generator=torch.Generator().manual_seed(4))
        transformer.decoder_norm.bias.normal_(generator=torch.Generator().manual_seed(5))
    src, pos, queries = _inputs()
    every = transformer(src, pos, queries, all_layers=True)
    torch.testing.assert_close(every[-1], transformer(src, pos, queries)[0])
    for i in range(len(transformer.decoder)):
        cut = copy.deepcopy(transformer)
        cut.decoder = cut.decoder[: i + 1]
        torch.testing.assert_close(every[i], cut(src, pos, queries)[0])
    assert (every[0] - every[1]).abs().max() > 1e-2
