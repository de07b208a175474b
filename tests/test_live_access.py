"""Who can reach the live view: a loopback bind unless allowed, and a log that says who can."""

import time

import pytest

from truss_live import access


def test_only_an_address_other_hosts_can_reach_needs_allow_remote():
    for address in ('127.0.0.1', '127.0.1.1', '::1', 'localhost'):
        access.check_bind(address, allow_remote=False)
    for address in ('0.0.0.0', '::', '192.0.2.7'):
        with pytest.raises(ValueError, match=f"address '{address}' is not a loopback address"
                                             '.*set allow_remote true'):
            access.check_bind(address, allow_remote=False)
        access.check_bind(address, allow_remote=True)
    with pytest.raises(ValueError, match="address 'no such host.invalid' is neither"):
        access.check_bind('no such host.invalid', allow_remote=True)


def test_the_log_says_who_can_reach_the_view_and_what_they_can_do():
    nodes = ['/fuzzy_fl_controller']
    local = access.reach('127.0.0.1', 8765, False, nodes)
    assert local.startswith('reachable from this machine only')
    assert local.endswith('read every relayed topic and the parameters of '
                          '/fuzzy_fl_controller')
    assert access.reach('127.0.0.1', 8765, True, nodes).endswith(', and set those parameters')
    everywhere = access.reach('0.0.0.0', 8765, True, nodes, ['192.0.2.2', '10.1.2.3'])
    assert everywhere.startswith('REMOTE ACCESS (allow_remote): bound to every interface of '
                                 'this machine (IPv4: ws://192.0.2.2:8765, ws://10.1.2.3:8765)')
    assert 'every web page open in a browser on such a host' in everywhere
    assert everywhere.endswith('without authentication and read every relayed topic and the '
                               'parameters of /fuzzy_fl_controller, and set those parameters')
    one = access.reach('192.0.2.2', 9000, False, [])
    assert one.startswith('REMOTE ACCESS (allow_remote): bound to ws://192.0.2.2:9000;')
    assert one.endswith('authentication and read every relayed topic')


def test_the_interface_addresses_are_the_kernels_local_ones_but_loopback():
    with open('/proc/net/fib_trie', encoding='ascii') as f:     # the kernel's routing tables
        lines = f.read().splitlines()
    local = {previous.split('-- ')[1] for previous, line in zip(lines, lines[1:])
             if line.strip() == '/32 host LOCAL'}
    assert set(access.interface_addresses()) == {a for a in local if not a.startswith('127.')}


def test_the_bridge_refuses_to_bind_every_interface_without_allow_remote(node_processes):
    bridge = node_processes('truss_live', 'live_bridge', '-p', 'port:=0',
                            '-p', 'address:=0.0.0.0')
    bridge.expected_exit_code = 2
    deadline = time.monotonic() + 30
    while bridge.poll() is None and time.monotonic() < deadline:
        time.sleep(0.05)
    assert bridge.poll() == 2, bridge.log_tail()
    assert "cannot start: address '0.0.0.0' is not a loopback address" in bridge.log_tail()
    assert 'address' not in bridge.status()             # it never served
