"""Another process holding an output folder, as a command writing there does (for the tests of that lock)."""
from contextlib import contextmanager
import signal
import subprocess
import sys

_HOLD = ("import sys, time\n"
         "from servo_cosim.scenarios.output.results import claim_output_folder\n"
         "claim = claim_output_folder(sys.argv[1])\n"  # kept: the claim ends when it is collected
         "claim.__enter__()\n"
         "print('held', flush=True)\n"
         "time.sleep(120)\n")


@contextmanager
def held_by_another_process(*folders):
    """Hold each folder from a process of its own while inside; yields their process ids.

    The processes are killed outright on the way out (the lock ends with them).
    """
    holders = [subprocess.Popen([sys.executable, "-c", _HOLD, str(folder)], stdout=subprocess.PIPE, text=True)
               for folder in folders]
    try:
        assert all(holder.stdout.readline() == "held\n" for holder in holders)
        yield [holder.pid for holder in holders]
    finally:
        for holder in holders:
            holder.send_signal(signal.SIGKILL)
            holder.wait()
            holder.stdout.close()
