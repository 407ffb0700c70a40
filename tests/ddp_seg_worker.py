"""Run under torchrun by test_distributed.py: a segmenter run that both ranks interrupt at the same point of
epoch 2 (after epoch 1's last.pt), then resume in the same process group.

    torchrun --standalone --nproc_per_node 2 tests/ddp_seg_worker.py REAL OUT EPOCHS
"""

import sys

import torch

from wastegan.distributed import init_from_env
from wastegan.seg.train import load_preset, train_segmenter


class Interrupted(Exception):
    pass


def main() -> None:
    real, out, epochs = sys.argv[1], sys.argv[2], int(sys.argv[3])
    torch.set_num_threads(1)
    ctx = init_from_env(torch.device("cpu"))
    cfg = load_preset("tiny", epochs=epochs, batch_size=4)
    gather, calls = ctx.gather, []

    def interrupt_in_epoch_two(obj):
        calls.append(1)
        if len(calls) == 2:  # both ranks, before epoch 2's state is written
            raise Interrupted
        return gather(obj)

    ctx.gather = interrupt_in_epoch_two
    try:
        train_segmenter(cfg, real, out, progress=False, device="cpu", dist=ctx)
    except Interrupted:
        pass
    else:
        raise SystemExit("the interruption did not happen")
    ctx.gather = gather
    state = torch.load(f"{out}/last.pt", weights_only=True)
    assert state["epoch"] == 1 and state["world_size"] == 2, (state["epoch"], state.get("world_size"))
    ctx.barrier()  # rank 0 has read the interrupted state before anyone writes again
    train_segmenter(cfg, real, out, resume=True, progress=False, device="cpu", dist=ctx)
    ctx.close()


if __name__ == "__main__":
    main()
