"""A Foxglove server as the live bridge configures its logging, under a flood of refusals.

    python tests/sdk_lock_probe.py SECONDS

A client floods the server with subscriptions of an unknown channel and second subscriptions
of a channel (refusals the SDK logs while it holds the client's channels or subscriptions
lock) while this process logs on one channel and opens and closes others (calls that hold the
GIL and wait for those locks) for SECONDS. Prints the number of those calls and exits 0, or
hangs in a deadlock (as with the SDK's default logging, at once): tests/test_live_hostile.py.
"""

import os
import sys
import threading
import time

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

import foxglove  # noqa: E402
from raw_websocket import RawWebSocket, text  # noqa: E402

from truss_live import sdk_log  # noqa: E402


def main(seconds: float) -> int:
    sdk_log.install(sdk_log.SdkLogCounter({}, threading.Lock(), lambda warn, line: None))
    context = foxglove.Context()
    server = foxglove.start_server(host='127.0.0.1', port=0, context=context)
    schema = foxglove.Schema(name='Probe', encoding='ros2msg', data=b'int32 a')
    channel = foxglove.Channel('/probe', message_encoding='cdr', schema=schema,
                               context=context)
    client = RawWebSocket(f'ws://127.0.0.1:{server.port}')
    (advertised,) = client.wait_for(lambda m: m.get('op') == 'advertise',
                                    'advertise')['channels']
    flood = b''.join(text({'op': 'subscribe', 'subscriptions': [{'id': 1, 'channelId': c}]})
                     for c in (advertised['id'], 999999)) * 20000

    def read():
        try:
            while True:
                client.receive()
        except OSError:
            pass
    threading.Thread(target=read, daemon=True).start()
    threading.Thread(target=client.send, args=(flood,), daemon=True).start()
    calls, end = 0, time.monotonic() + seconds
    while time.monotonic() < end:
        channel.log(b'\0\1\0\0\1\0\0\0')
        foxglove.Channel(f'/probe_{calls}', message_encoding='cdr', schema=schema,
                         context=context).close()
        calls += 1
    server.stop()
    print(calls)
    return 0


if __name__ == '__main__':
    sys.exit(main(float(sys.argv[1])))
