"""DETR's encoder-decoder on torch.nn's layers, with ALGT's query convention.

Encoder: self-attention over the h*w feature tokens; the fixed positional encoding is added to the
queries and keys (never the values) at every layer, as in DETR. Decoder: the n_Q learned query
embeddings are the decoder input itself (no separate query positional encoding, per the method);
cross-attention keys are ``memory + pos``, values ``memory``. Post-norm layers as DETR, a final
LayerNorm on the decoder output.

torch's ``TransformerEncoderLayer``/``TransformerDecoderLayer`` hold the parameters; their own
``forward`` has no way to add an encoding to the keys only, so the forward below reuses their
sub-modules (attention, feed-forward, norms, dropouts) in their post-norm order.
"""

from __future__ import annotations

import torch
from torch import nn

__all__ = ["Transformer", "build"]


def _feed_forward(layer: nn.Module, x: torch.Tensor) -> torch.Tensor:
    return layer.linear2(layer.dropout(layer.activation(layer.linear1(x))))


class EncoderLayer(nn.TransformerEncoderLayer):
    def forward(self, src: torch.Tensor, pos: torch.Tensor) -> torch.Tensor:  # type: ignore[override]
        q = k = src + pos
        src = self.norm1(src + self.dropout1(self.self_attn(q, k, src, need_weights=False)[0]))
        return self.norm2(src + self.dropout2(_feed_forward(self, src)))


class DecoderLayer(nn.TransformerDecoderLayer):
    def forward(self, tgt: torch.Tensor, memory: torch.Tensor, pos: torch.Tensor,  # type: ignore[override]
                self_mask: torch.Tensor | None = None) -> torch.Tensor:
        tgt = self.norm1(tgt + self.dropout1(self.self_attn(tgt, tgt, tgt, attn_mask=self_mask, need_weights=False)[0]))
        attended = self.multihead_attn(tgt, memory + pos, memory, need_weights=False)[0]
        tgt = self.norm2(tgt + self.dropout2(attended))
        return self.norm3(tgt + self.dropout3(_feed_forward(self, tgt)))


class Transformer(nn.Module):
    """src (B, N, c) tokens, pos (B or 1, N, c), queries (B, Q, c) -> decoder output (1, B, Q, c),
    or with ``all_layers`` every decoder layer's output (n_dec, B, Q, c), each through the final
    LayerNorm (DETR's auxiliary losses). ``query_mask`` (Q, Q) bool, True = may not attend: limits
    the decoder's self-attention (query groups, :class:`algt.models.algt.ALGT`). ``return_memory``:
    ``(decoder output, encoder output (B, N, c))``."""

    def __init__(self, dim: int = 128, nheads: int = 8, enc_layers: int = 4, dec_layers: int = 4,
                 dim_feedforward: int = 1024, dropout: float = 0.1):
        super().__init__()
        kw = dict(d_model=dim, nhead=nheads, dim_feedforward=dim_feedforward, dropout=dropout, batch_first=True)
        self.encoder = nn.ModuleList([EncoderLayer(**kw) for _ in range(enc_layers)])
        self.decoder = nn.ModuleList([DecoderLayer(**kw) for _ in range(dec_layers)])
        self.decoder_norm = nn.LayerNorm(dim)
        for p in self.parameters():
            if p.dim() > 1:
                nn.init.xavier_uniform_(p)

    def forward(self, src: torch.Tensor, pos: torch.Tensor, queries: torch.Tensor,
                all_layers: bool = False, query_mask: torch.Tensor | None = None,
                return_memory: bool = False):
        memory = src
        for layer in self.encoder:
            memory = layer(memory, pos)
        out, outputs = queries, []
        for layer in self.decoder:
            out = layer(out, memory, pos, query_mask)
            if all_layers:
                outputs.append(self.decoder_norm(out))
        hs = torch.stack(outputs) if all_layers else self.decoder_norm(out)[None]
        return (hs, memory) if return_memory else hs


def build(cfg: dict) -> Transformer:
    return Transformer(dim=cfg["hidden_dim"], nheads=cfg["nheads"], enc_layers=cfg["enc_layers"],
                       dec_layers=cfg["dec_layers"], dim_feedforward=cfg["dim_feedforward"], dropout=cfg["dropout"])
