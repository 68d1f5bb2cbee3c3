"""What the process tests ask of /proc."""


def alive(pids) -> list[int]:
    """Running processes among pids (a zombie waiting to be reaped has already exited)."""
    running = []
    for pid in pids:
        try:
            with open(f"/proc/{pid}/stat") as fh:
                state = fh.read().rsplit(")", 1)[1].split()[0]
        except FileNotFoundError:
            continue
        if state != "Z":
            running.append(pid)
    return running
