"""The Pole-Image encoder: its network (model.py), its checkpoint file (checkpoint.py) and its
embeddings (embedding.py). 05_train trains it; the `Encoder` descriptor (spl/descriptors/) reads
05's embeddings or embeds new images with it (07's sweep)."""
