"""A franky-sim server (simulated FR3 speaking the libfranka protocol) in its own process, for
tests/test_hardware_franky.py.

    python -m tests.franky_sim_server HOST [HOST ...]

Binds the first free loopback address among the candidates (libfranka's port 1337 is fixed, so
the address is what must be free), prints ``READY <address>`` once it listens, and runs the 1 kHz
simulation loop until its stdin closes. A process of its own keeps the server's Python loop from
competing for the test's GIL while franky's control loop calls back into Python every cycle.
"""

import sys
import threading


def main(candidates: list[str]) -> None:
    import franky_sim
    from franky_sim.mujoco_simulator import MujocoSimulator

    sim = MujocoSimulator()
    sim.init()
    sim.add_robot()
    server = franky_sim.SimulationServer(sim, hostname_candidates=candidates)
    server.init()

    def stop_on_eof():
        sys.stdin.read()  # returns when the parent closes our stdin (or dies)
        server.running = False

    threading.Thread(target=stop_on_eof, daemon=True).start()
    print("READY", server.robot_servers[0].hostname, flush=True)
    try:
        server.run_forever()
    finally:
        server.cleanup()
        sim.cleanup()


if __name__ == "__main__":
    main(sys.argv[1:])
