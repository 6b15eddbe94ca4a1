"""LCM URLs checked before anything heavy is imported or printed (a bad --lcm-url: one line, exit 2)."""

import ipaddress
from urllib.parse import urlsplit

from moca_drake.errors import InputError

#: Drake's default LCM URL with ttl=0: the multicast does not leave this machine.
DEFAULT_LCM_URL = "udpm://239.255.76.67:7667?ttl=0"
#: LCM's providers (lcm_create's URL grammar: provider://network?options).
LCM_PROVIDERS = ("udpm", "memq", "file", "tcpq", "mpudpm")


def CheckLcmUrl(url: str, option: str = "--lcm-url") -> str:
    """``url`` if LCM can open it: a provider LCM knows and, for udpm, an IPv4 multicast address
    (224.0.0.0 to 239.255.255.255) and a port; InputError naming ``option`` otherwise."""
    provider, sep, _ = url.partition("://")
    if not sep or provider not in LCM_PROVIDERS:
        raise InputError(f"{option} {url}: not an LCM URL (PROVIDER://NETWORK?OPTIONS, the provider one of "
                         f"{', '.join(LCM_PROVIDERS)}; e.g. {DEFAULT_LCM_URL}).")
    if provider == "udpm":
        parts = urlsplit(url)
        try:
            address, port = ipaddress.ip_address(parts.hostname or ""), parts.port
        except ValueError as e:
            raise InputError(f"{option} {url}: udpm needs MULTICAST_ADDRESS:PORT ({e}).") from None
        if not (address.version == 4 and address.is_multicast) or port is None or not 1 <= port <= 65535:
            raise InputError(f"{option} {url}: udpm needs an IPv4 multicast address (224.0.0.0 to 239.255.255.255) "
                             "and a port 1-65535.")
    return url
