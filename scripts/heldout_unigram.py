#!/usr/bin/env python3
"""Held-out code length of a segmentation's lexicon under the unigram word code.

Usage: scripts/heldout_unigram.py TRAIN_WORDS TEST_TEXT [TRAIN_WORDS ...]

TRAIN_WORDS: one document per line, words separated by spaces (what `articulate chunk` writes);
TEST_TEXT: documents not seen by the chunker (spaces, if any, are removed). The lexicon's counts
price the test documents: a known word w costs -ln(#(w) / (N + K)), a new one the escape
-ln(K / (N + K)) plus its letters and the end-of-word letter under the dictionary's letter
frequencies (K types, N tokens); each test document is read the cheapest way (words of at most
25 letters), and the sum over the test documents is printed in nats. A lexicon that merged
collocations into words (undersegmented) only wins here if the unigram code really prefers it on
data it was not fitted to.
"""
import collections
import math
import sys


def lexicon(path):
    words = [w for line in open(path) for w in line.split()]
    counts = collections.Counter(words)
    letters = collections.Counter()
    for w in counts:
        letters.update(w)
        letters["#"] += 1
    return counts, len(words), letters


def heldout(counts, n_tokens, letters, docs):
    k = len(counts)
    m = sum(letters.values())
    total = 0.0
    for doc in docs:
        best = [0.0] + [math.inf] * len(doc)
        for j in range(1, len(doc) + 1):
            for i in range(max(0, j - 25), j):
                w = doc[i:j]
                if w in counts:
                    c = -math.log(counts[w] / (n_tokens + k))
                else:
                    c = -math.log(k / (n_tokens + k)) - math.log(letters["#"] / m)
                    c += sum(-math.log(max(letters[a], 0.5) / m) for a in w)
                best[j] = min(best[j], best[i] + c)
        total += best[-1]
    return total


def main():
    if len(sys.argv) < 3:
        sys.exit(__doc__)
    test = ["".join(line.split()) for line in open(sys.argv[2])]
    test = [d for d in test if d]
    for path in [sys.argv[1]] + sys.argv[3:]:
        counts, n, letters = lexicon(path)
        print(f"{path}: {len(counts)} types, {n} tokens; held-out {heldout(counts, n, letters, test):.1f} nats")


if __name__ == "__main__":
    main()
