<?xml version="1.0" encoding="UTF-8"?>
<!-- guidelock's Cyclone DDS configuration for a real network (daemon, operators' consoles and
     monitoring on different hosts). Not the default: the loopback-only configuration
     (cyclonedds-loopback.xml) is what every program uses unless CYCLONEDDS_URI points here.

     Everything is chosen explicitly, nothing is left for Cyclone to pick:
       - one network interface, by name: ${GUIDELOCK_DDS_INTERFACE} (e.g. eth1, the control-room
         network; never a public-facing interface);
       - no multicast: discovery is unicast to the listed peers only;
       - the peers: every other guidelock host of the domain, by address. The template takes one
         peer from ${GUIDELOCK_DDS_PEER}; for more hosts, copy this file to /etc/guidelock/ and
         add one <Peer Address="..."/> line per host (the daemon's host lists every console and
         monitor, each console lists the daemon's host).
     Cyclone expands ${VAR} from the environment when it reads the file, so one copy serves every
     host:  GUIDELOCK_DDS_INTERFACE=eth1 GUIDELOCK_DDS_PEER=192.168.10.2 \
            CYCLONEDDS_URI=file:///etc/guidelock/cyclonedds-network.xml guidelockd ...
     An unset variable is an error (${VAR:?...}): the participant is not created and Cyclone's
     message names the variable, so Cyclone never falls back to picking an interface itself.
     Use DDS Security (docs/security.md) on any network that is not physically closed. -->
<CycloneDDS xmlns="https://cdds.io/config">
  <Domain Id="any">
    <General>
      <Interfaces>
        <NetworkInterface name="${GUIDELOCK_DDS_INTERFACE:?set GUIDELOCK_DDS_INTERFACE to the control network interface}" multicast="false"/>
      </Interfaces>
      <AllowMulticast>false</AllowMulticast>
    </General>
    <Discovery>
      <ParticipantIndex>auto</ParticipantIndex>
      <MaxAutoParticipantIndex>60</MaxAutoParticipantIndex>
      <Peers>
        <Peer Address="${GUIDELOCK_DDS_PEER:?set GUIDELOCK_DDS_PEER to the other guidelock host}"/>
      </Peers>
    </Discovery>
    <!-- The largest sample accepted or sent: a Command's strings are unbounded (so that an
         over-long value is answered with a reason), and this bounds what one can cost (with
         the daemon's [daemon] command_queue, 256: 16 MiB at most waiting for it). The largest
         guidelock samples, a full Telemetry batch or Parameters, are about 13 kB; the largest
         valid Command about 4 kB. Larger samples are dropped with a warning in the log. -->
    <Internal>
      <MaxSampleSize>64KiB</MaxSampleSize>
    </Internal>
  </Domain>
</CycloneDDS>
