<?xml version="1.0" encoding="UTF-8"?>
<!-- guidelock's default Cyclone DDS configuration: loopback only. Every guidelock program uses it
     unless CYCLONEDDS_URI is set (the daemon and the clients embed this very file at build time).
     No multicast, unicast discovery to 127.0.0.1 only, participant indices chosen automatically;
     Cyclone 0.10.2 starts only MaxAutoParticipantIndex processes per host, so keep it well above
     what runs at once (every guidelockctl call counts while it runs). -->
<CycloneDDS xmlns="https://cdds.io/config">
  <Domain Id="any">
    <General>
      <Interfaces>
        <NetworkInterface name="lo" multicast="false"/>
      </Interfaces>
      <AllowMulticast>false</AllowMulticast>
    </General>
    <Discovery>
      <ParticipantIndex>auto</ParticipantIndex>
      <MaxAutoParticipantIndex>60</MaxAutoParticipantIndex>
      <Peers>
        <Peer Address="127.0.0.1"/>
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
