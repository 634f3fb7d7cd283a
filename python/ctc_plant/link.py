"""The plant's end of a loop (shared/src/transport/ipc.rs LinkBuilder::plant):
the four iceoryx2 services of loop NAME, configured for a control loop
(latest value only: subscriber buffer 1, no history, safe overflow; one
publisher, one subscriber), opened with the loop identity or created with it.

* `ctc/NAME/state` (StateSample.v2, published here) and `ctc/NAME/command`
  (CommandSample.v2, received here);
* the events `ctc/NAME/state-ready` (notified here) and `ctc/NAME/command-ready`.
"""

from __future__ import annotations

import ctypes
import time

from .identity import ALLOW_KEY, HASH_KEY, PARAMETERS_KEY, Identity
from .samples import CommandSample, StateSample


class Refused(Exception):
    """The loop refused this plant (exit code 3)."""


class Stop:
    """Set by SIGINT/SIGTERM: the loop stops at the next period."""

    requested = False


STOP = Stop()


def monotonic_ns() -> int:
    return time.clock_gettime_ns(time.CLOCK_MONOTONIC)


class PlantLink:
    """The plant's end of a loop: publishes states, receives commands."""

    def __init__(self, iox2, loop_name: str, identity: Identity, state_type: type = StateSample):
        self.iox2 = iox2
        self.loop_name = loop_name
        self.identity = identity
        self.model_differences: list[str] = []
        iox2.set_log_level(iox2.LogLevel.Error)
        self.node = (
            iox2.NodeBuilder.new()
            .name(iox2.NodeName.new(f"ctc-plant-{loop_name}"))
            # SIGINT/SIGTERM are ours: the loop stops at the next period (see cli).
            .signal_handling_mode(iox2.SignalHandlingMode.Disabled)
            .create(iox2.ServiceType.Ipc)
        )
        state, command, state_ready, command_ready = (
            f"ctc/{loop_name}/state",
            f"ctc/{loop_name}/command",
            f"ctc/{loop_name}/state-ready",
            f"ctc/{loop_name}/command-ready",
        )
        self.tx_service, peer = self._pubsub(state, state_type)
        self.rx_service, _ = self._pubsub(command, CommandSample)
        if peer is not None and peer[0]:
            differences, allows = peer
            if not allows:
                raise Refused(
                    f"loop `{loop_name}`: the peer's model has other parameters ({', '.join(differences)}); "
                    "start the controller with --allow-model-mismatch to run a plant that differs on purpose"
                )
            self.model_differences = differences

        def taken(e: Exception) -> Refused:
            return Refused(f"loop `{loop_name}` already has a plant ({e})")

        try:
            self.publisher = self.tx_service.publisher_builder().create()
            self.subscriber = self.rx_service.subscriber_builder().create()
            self.state_ready = self._event(state_ready)
            self.notifier = self.state_ready.notifier_builder().create()
            self.listener = self._event(command_ready).listener_builder().create()
        except (iox2.PublisherCreateError, iox2.SubscriberCreateError) as e:
            raise taken(e) from e
        except (iox2.NotifierCreateError, iox2.ListenerCreateError) as e:
            raise taken(e) from e

    def _attributes_specifier(self):
        iox2 = self.iox2
        spec = iox2.AttributeSpecifier.new()
        for key, value in self.identity.attributes():
            spec = spec.define(iox2.AttributeKey.new(key), iox2.AttributeValue.new(value))
        return spec

    def _attributes_verifier(self):
        iox2 = self.iox2
        v = iox2.AttributeVerifier.new()
        for key, value in self.identity.entries:
            v = v.require(iox2.AttributeKey.new(key), iox2.AttributeValue.new(value))
        return v

    def _builder(self, name: str, sample_type: type):
        # control_loop_service: latest value only, one publisher, one subscriber.
        return (
            self.node.service_builder(self.iox2.ServiceName.new(name))
            .publish_subscribe(sample_type)
            .subscriber_max_buffer_size(1)
            .history_size(0)
            .enable_safe_overflow(True)
            .max_publishers(1)
            .max_subscribers(1)
        )

    @staticmethod
    def _attribute(service, key: str, iox2) -> str | None:
        values = service.attributes.key_values(iox2.AttributeKey.new(key))
        return values[0].to_string() if values else None

    def _pubsub(self, name: str, sample_type: type):
        """Opens the loop's service (verifying the structure) or creates it with our attributes."""
        iox2 = self.iox2
        for _ in range(100):
            try:
                service = self._builder(name, sample_type).open_with_attributes(self._attributes_verifier())
                theirs = self._attribute(service, PARAMETERS_KEY, iox2) or ""
                their_hash = self._attribute(service, HASH_KEY, iox2)
                allows = self._attribute(service, ALLOW_KEY, iox2) == "true"
                return service, (self.identity.differences(theirs, their_hash), allows)
            except iox2.PublishSubscribeOpenError as e:
                reason = str(e)
                if reason == "DoesNotExist":
                    try:
                        return self._builder(name, sample_type).create_with_attributes(
                            self._attributes_specifier()
                        ), None
                    except iox2.PublishSubscribeCreateError as c:
                        if str(c) in ("AlreadyExists", "IsBeingCreatedByAnotherInstance"):
                            time.sleep(0.002)
                            continue
                        raise Refused(f"iceoryx2: create service `{name}`: {c}") from c
                if reason == "IncompatibleAttributes":
                    theirs = self._builder(name, sample_type).open()
                    differences = []
                    for key, ours in self.identity.entries:
                        value = self._attribute(theirs, key, iox2) or "(none)"
                        if value != ours:
                            differences.append(f"{key} is {value} there, {ours} here")
                    raise Refused(
                        f"loop `{self.loop_name}`: the peer runs a different scenario: {', '.join(differences)}"
                    ) from e
                if reason == "IncompatibleTypes":
                    raise Refused(
                        f"loop `{self.loop_name}`: service `{name}` carries another sample type than "
                        f"`{sample_type.type_name()}` of {ctypes.sizeof(sample_type)} bytes, alignment "
                        f"{ctypes.alignment(sample_type)} (type name, size or alignment differ)"
                    ) from e
                if reason in ("InternalFailure", "ServiceInCorruptedState"):
                    # A service another instance is still creating reads as corrupt briefly.
                    time.sleep(0.002)
                    continue
                raise Refused(f"iceoryx2: open service `{name}`: {reason}") from e
        raise Refused(f"iceoryx2: open or create service `{name}`: gave up after 100 attempts")

    def _event(self, name: str):
        return (
            self.node.service_builder(self.iox2.ServiceName.new(name))
            .event()
            .max_notifiers(1)
            .max_listeners(1)
            .open_or_create()
        )

    def peer_connected(self) -> bool:
        return (
            self.tx_service.dynamic_config.number_of_subscribers > 0
            and self.rx_service.dynamic_config.number_of_publishers > 0
        )

    def wait_for_peer(self, timeout: float) -> bool:
        end = time.monotonic() + timeout
        while not self.peer_connected():
            if time.monotonic() > end or STOP.requested:
                return False
            time.sleep(0.0002)
        return True

    def send(self, fill) -> None:
        """Loans a sample, writes it in place, sends it and notifies the controller."""
        sample = self.publisher.loan_uninit()
        payload = sample.payload().contents
        ctypes.memset(ctypes.addressof(payload), 0, ctypes.sizeof(payload))
        fill(payload)
        sample.assume_init().send()
        if self.state_ready.dynamic_config.number_of_listeners > 0:
            self.notifier.notify()

    def try_receive(self) -> CommandSample | None:
        """The newest command that arrived, if any (older ones are dropped), as a copy."""
        newest = None
        while True:
            sample = self.subscriber.receive()
            if sample is None:
                return newest
            newest = CommandSample.from_buffer_copy(sample.payload().contents)

    def receive_until(self, deadline_ns: int, spin: bool) -> CommandSample | None:
        """Waits for the next command until the CLOCK_MONOTONIC deadline: spinning, or on the event."""
        while True:
            command = self.try_receive()
            if command is not None:
                return command
            now = monotonic_ns()
            if now >= deadline_ns or STOP.requested:
                return None
            if not spin:
                # Bounded naps so that a stop request is seen promptly.
                nap = min(deadline_ns - now, 50_000_000)
                self.listener.timed_wait(self.iox2.Duration.from_nanos(nap))
