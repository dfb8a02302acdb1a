"""Writes the seed corpus of the vehicle_messages fuzz target: realistic client messages as
[message index, client, time step, payload length, payload] records (payloads packed by pymavlink).
Usage: .venv/bin/python gateway/fuzz/make_seeds.py gateway/fuzz/seeds/vehicle_messages"""
import os, sys
os.environ["MAVLINK20"] = "1"
from pymavlink.dialects.v20 import development as d
IDS = [0,2,4,11,20,21,23,37,38,39,40,41,43,44,45,47,51,66,69,70,73,75,76,77,109,110,111,139,253,256,30,400]
mav = d.MAVLink(None, srcSystem=255, srcComponent=190)
def rec(msg, client=0, step=1):
    buf = msg.pack(mav)
    n = buf[1]
    payload = buf[10:10 + n]
    return bytes([IDS.index(msg.id), client, step, n]) + payload
C = d
seeds = {
 "commands": [d.MAVLink_command_long_message(1,1,C.MAV_CMD_REQUEST_MESSAGE,0,148,0,0,0,0,0,0),
              d.MAVLink_command_long_message(1,1,C.MAV_CMD_DO_SET_MODE,0,1,10,0,0,0,0,0),
              d.MAVLink_command_long_message(1,1,C.MAV_CMD_COMPONENT_ARM_DISARM,0,1,0,0,0,0,0,0),
              d.MAVLink_command_long_message(1,1,C.MAV_CMD_DO_SET_SERVO,0,2,1700,0,0,0,0,0),
              d.MAVLink_command_long_message(1,1,C.MAV_CMD_SET_MESSAGE_INTERVAL,0,30,100000,0,0,0,0,0),
              d.MAVLink_command_int_message(1,1,0,C.MAV_CMD_DO_SET_ACTUATOR,0,0,0.5,0,0,0,0,0,0)],
 "params": [d.MAVLink_param_request_list_message(1,1), d.MAVLink_param_request_read_message(1,1,b"SR_ATT_HZ",-1),
            d.MAVLink_param_set_message(1,1,b"SR_ATT_HZ",10.0,9), d.MAVLink_param_request_read_message(1,1,b"",3)],
 "mission": [d.MAVLink_mission_count_message(1,1,2,0), d.MAVLink_mission_item_int_message(1,1,0,0,16,0,1,0,0,0,0,-199000000,-439000000,800,0),
             d.MAVLink_mission_item_int_message(1,1,1,0,16,0,1,0,0,0,0,-199100000,-439100000,800,0),
             d.MAVLink_mission_request_list_message(1,1,0), d.MAVLink_mission_request_int_message(1,1,0,0),
             d.MAVLink_mission_ack_message(1,1,0,0), d.MAVLink_mission_clear_all_message(1,1,1)],
 "control": [d.MAVLink_heartbeat_message(6,8,0,0,4,3), d.MAVLink_set_mode_message(1,1,10),
             d.MAVLink_rc_channels_override_message(1,1,1500,1600,1400,1000,0,0,0,0),
             d.MAVLink_manual_control_message(1,100,-200,500,0,0),
             d.MAVLink_set_actuator_control_target_message(0,0,1,1,[0.1,0.2,0,0.5,0,0,0,0]),
             d.MAVLink_timesync_message(0,123456), d.MAVLink_ping_message(1,2,0,0),
             d.MAVLink_request_data_stream_message(1,1,0,4,1)],
}
out = sys.argv[1]
for name, msgs in seeds.items():
    with open(os.path.join(out, name), "wb") as f:
        f.write(b"".join(rec(m, i % 3, 3) for i, m in enumerate(msgs)))
print("ok")
