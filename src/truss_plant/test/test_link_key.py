"""Key files of a keyed UDP link, and the loopback rule of an unkeyed one."""

import os

import pytest

from truss_plant.hardware.link_key import KeyFileError, check_bind, is_loopback, load_key


def _key_file(tmp_path, text, mode=0o600):
    path = tmp_path / 'truss.key'
    path.write_text(text)
    os.chmod(path, mode)
    return str(path)


def test_a_key_file_holds_hex_digits_on_one_line(tmp_path):
    key = os.urandom(32)
    assert load_key(_key_file(tmp_path, f'  {key.hex()}\n')) == key
    assert load_key(_key_file(tmp_path, key.hex().upper() + 'ab', 0o400)) == key + b'\xab'


@pytest.mark.parametrize('text, mode, reason', [
    ('ab' * 32, 0o644, 'is open to group or others (mode 0644): chmod 600 {path}'),
    ('ab' * 32, 0o620, 'is open to group or others (mode 0620)'),
    ('ab' * 31, 0o600, 'holds a 31-byte key; at least 32 bytes (64 hex digits) are needed'),
    ('', 0o600, 'holds a 0-byte key'),
    ('secret password of the lab', 0o600, 'does not hold a key as hex digits on one line'),
    ('ab' * 32 + '\n' + 'cd' * 32, 0o600, 'does not hold a key as hex digits on one line'),
    ('\xe9' * 64, 0o600, 'does not hold a key as hex digits'),
], ids=['world-readable', 'group-writable', 'short', 'empty', 'a password', 'two lines',
        'not ascii'])
def test_an_unusable_key_file_is_refused_naming_why(tmp_path, text, mode, reason):
    path = _key_file(tmp_path, text, mode)
    with pytest.raises(KeyFileError) as info:
        load_key(path)
    assert str(info.value).startswith(f'key file {path} ')
    assert reason.format(path=path) in str(info.value)


def test_a_missing_key_file_or_a_directory_is_refused(tmp_path):
    with pytest.raises(KeyFileError, match='key file .*/none: cannot read it: No such file'):
        load_key(str(tmp_path / 'none'))
    with pytest.raises(KeyFileError, match='is not a regular file'):
        load_key(str(tmp_path))


def test_an_unkeyed_link_binds_loopback_only_unless_allowed():
    assert is_loopback('127.0.0.1') and is_loopback('localhost') and is_loopback('127.0.0.2')
    assert not is_loopback('0.0.0.0') and not is_loopback('no-such-host.invalid')
    check_bind('127.0.0.1', keyed=False, allow_remote=False, what='--bind', override='x')
    with pytest.raises(ValueError, match='--bind 0.0.0.0 is not a loopback address and the '
                       'link has no key: .*or use --allow-remote to bind it unkeyed'):
        check_bind('0.0.0.0', False, False, '--bind', 'use --allow-remote')
    check_bind('0.0.0.0', keyed=True, allow_remote=False, what='--bind', override='x')
    check_bind('0.0.0.0', keyed=False, allow_remote=True, what='--bind', override='x')
