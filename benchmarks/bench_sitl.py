"""Lockstep SITL speed: tri-sim and tri-autopilot as two processes over UDP, simulated s per wall s.

The GCS side is a pymavlink client that asks for ATTITUDE at 1 Hz of sim time only (so that it
costs nothing) and reads the sim clock from it; a second run streams what `tri-gcs log` records
at 500 Hz, to show the price of full-rate logging.
"""
import time

from _common import emit

from gcs_tools.connection import GcsClient, mav
from gcs_tools.log import TelemetryLogger
from gcs_tools.scenario import LOG_STREAMS, SitlProcesses, prepare

WALL_S = 10.0


def measure(controller: str, estimator: str, logging: bool, tmp: str) -> float:
    with SitlProcesses(controller=controller, estimator=estimator) as sitl:
        client = GcsClient(sitl.gcs_endpoint)
        try:
            client.wait_heartbeat(20)
            for msg_id in (mav.MAVLINK_MSG_ID_ATTITUDE_QUATERNION, *LOG_STREAMS):
                client.set_message_rate(msg_id, 0)
            if logging:
                prepare(client, 500.0)
                logger = TelemetryLogger(f"{tmp}/bench.mcap")
                client.listeners.append(logger)
            else:
                client.set_message_rate(mav.MAVLINK_MSG_ID_ATTITUDE, 10)
            client.wait_type("ATTITUDE", 5)
            t0_sim, t0 = client.sim_time_s, time.monotonic()
            while time.monotonic() - t0 < WALL_S:
                client.pump(0.05)
            speed = (client.sim_time_s - t0_sim) / (time.monotonic() - t0)
            if logging:
                logger.close()
            return speed
        finally:
            client.close()


def main() -> None:
    import tempfile

    with tempfile.TemporaryDirectory() as tmp:
        for controller, estimator in (("ftc", "mahony"), ("smc", "mahony"), ("ftc", "truth")):
            emit(f"sitl_lockstep_speed_x_{controller}_{estimator}", measure(controller, estimator, False, tmp),
                 "x real time", wall_s=WALL_S)
        emit("sitl_lockstep_speed_x_ftc_logging_500hz", measure("ftc", "truth", True, tmp), "x real time",
             wall_s=WALL_S)


if __name__ == "__main__":
    main()
