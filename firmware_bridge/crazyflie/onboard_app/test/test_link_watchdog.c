/*
 * Host test of link_watchdog.c's rules: the app source is compiled as is
 * against stand-in headers (stub/) and a 1 ms-step model of the parts of the
 * firmware it talks to (commander priority and inactivity, high-level planner,
 * radiolink's 1 s activity timeout, supervisor "is flying").
 *
 * The model follows the firmware code read at upstream 2a18fc29:
 *  - a streamed (CRTP) setpoint sets priority CRTP and stops the planner;
 *  - commanderRelaxPriority() sets priority LOWEST (== HIGHLEVEL);
 *  - with priority HIGHLEVEL an active planner feeds fresh setpoints (inactivity 0),
 *    a stopped one feeds the null setpoint (motors off);
 *  - radiolink reports the link down 1000 ms after the last packet.
 *
 *   make -C test        (host gcc; not part of the firmware build)
 */
#include <setjmp.h>
#include <stdlib.h>
#include <math.h>

#include "../src/link_watchdog.c"

enum { HL_DISABLED, HL_IDLE, HL_ACTIVE };

static TickType_t tick;
static TickType_t endTick;
static jmp_buf done;

static int prio = COMMANDER_PRIORITY_DISABLE;
static TickType_t lastUpdate;
static int hl = HL_DISABLED;
static TickType_t trajEnd;
static bool streaming;          // ground station sends setpoints (every 10 ms)
static bool radioUp;            // ground station sends packets at all
static TickType_t lastPacket;
static bool flying;
static float z = 1.0f;
static float lastLandDuration = -1.0f;
static int goTos, lands, stops, relaxes;
static TickType_t motorsOffSince;

static void worldStep(void)
{
  tick++;
  if (radioUp) {
    lastPacket = tick;
    if (streaming && tick % 10 == 0) {
      prio = COMMANDER_PRIORITY_CRTP;
      lastUpdate = tick;
      if (hl != HL_DISABLED) {
        hl = HL_IDLE;   // commanderSetSetpoint(): crtpCommanderHighLevelStop()
      }
    }
  }
  if (prio == COMMANDER_PRIORITY_HIGHLEVEL && hl == HL_ACTIVE) {
    lastUpdate = tick;
  }
  // Null setpoint from a stopped planner in charge: motors off, not flying
  // after the supervisor's hysteresis.
  if (flying && prio == COMMANDER_PRIORITY_HIGHLEVEL && hl == HL_IDLE) {
    if (motorsOffSince == 0) {
      motorsOffSince = tick;
    } else if (tick - motorsOffSince > 2000) {
      flying = false;
    }
  } else {
    motorsOffSince = 0;
  }
}

TickType_t xTaskGetTickCount(void) { return tick; }
void vTaskDelayUntil(TickType_t *prev, const TickType_t inc)
{
  while (tick < *prev + inc) {
    worldStep();
    if (tick > endTick) {
      longjmp(done, 1);
    }
  }
  *prev += inc;
}
uint32_t commanderGetInactivityTime(void) { return tick - lastUpdate; }
int commanderGetActivePriority(void) { return prio; }
void commanderRelaxPriority(void) { prio = COMMANDER_PRIORITY_LOWEST; relaxes++; }
bool crtpIsConnected(void) { return tick - lastPacket < 1000; }
bool crtpCommanderHighLevelIsStopped(void) { return hl == HL_IDLE; }
int crtpCommanderHighLevelGoTo(const float x, const float y, const float zz, const float yaw, const float d, const bool rel)
{
  if (!(x == 0.0f && y == 0.0f && zz == 0.0f && yaw == 0.0f && d == 1.0f && rel)) abort();
  hl = HL_ACTIVE; trajEnd = tick + 1000; goTos++;
  return 0;
}
int crtpCommanderHighLevelLand(const float h, const float d)
{
  if (h != 0.0f) abort();
  hl = HL_ACTIVE; trajEnd = tick + (TickType_t)(d * 1000.0f); lastLandDuration = d; lands++;
  return 0;
}
int crtpCommanderHighLevelStop(void) { hl = HL_IDLE; stops++; return 0; }
bool crtpCommanderHighLevelIsTrajectoryFinished(void) { return tick >= trajEnd; }
bool supervisorIsFlying(void) { return flying; }
logVarId_t logGetVarId(const char* g, const char* n) { (void)g; (void)n; return 7; }
float logGetFloat(logVarId_t id) { (void)id; return z; }

// Runs appMain until tick `until`, then returns (appMain's loop resumes on
// the next call: its locals are lost, but it re-reads everything each pass).
static void runUntil(TickType_t until)
{
  endTick = until;
  if (setjmp(done) == 0) {
    appMain();
  }
}

static int failures;
#define CHECK(cond) do { if (!(cond)) { printf("FAIL %s:%d: %s (tick %u, state %u)\n", \
  __FILE__, __LINE__, #cond, (unsigned)tick, (unsigned)state); failures++; } } while (0)

static void reset(void)
{
  tick = 0; prio = COMMANDER_PRIORITY_DISABLE; lastUpdate = 0; hl = HL_DISABLED; trajEnd = 0;
  streaming = true; radioUp = true; lastPacket = 0; flying = true; z = 1.0f;
  lastLandDuration = -1.0f; goTos = lands = stops = relaxes = 0; motorsOffSince = 0;
  enable = 1; holdMs = 300; landMs = 9000; landVel = 0.2f;
  state = LINKWD_IDLE; linkDown = false; linkDownSince = 0; landStopped = false; hoverSince = 0;
  refusedReported = false;
}

int main(void)
{
  // 1. Disabled: nothing, ever.
  reset(); enable = 0;
  runUntil(2000); streaming = false; radioUp = false;
  runUntil(20000);
  CHECK(state == LINKWD_IDLE && goTos == 0 && lands == 0 && relaxes == 0);

  // 3 + 5. Stream stops (link up): hover after > 300 ms; stream back: idle.
  reset();
  runUntil(2000); CHECK(state == LINKWD_IDLE && goTos == 0);
  streaming = false;                       // last setpoint at tick 2000
  runUntil(2300); CHECK(state == LINKWD_IDLE && goTos == 0);
  runUntil(2340); CHECK(state == LINKWD_HOVERING && goTos == 1 && relaxes == 1);
  CHECK(prio == COMMANDER_PRIORITY_HIGHLEVEL && hl == HL_ACTIVE);
  runUntil(8000); CHECK(state == LINKWD_HOVERING && lands == 0 && goTos == 1);
  streaming = true;
  runUntil(8040); CHECK(state == LINKWD_IDLE && prio == COMMANDER_PRIORITY_CRTP);
  streaming = false;                       // and again
  runUntil(8400); CHECK(state == LINKWD_HOVERING && goTos == 2);

  // 3 + 4. Radio lost while streaming: hover, land 9 s into the hover (before
  // the link-down trigger, 1 s later), stop the planner when the landing is
  // done, idle once not flying.
  reset();
  runUntil(2000); streaming = false; radioUp = false;   // last packet 2000
  runUntil(2340); CHECK(state == LINKWD_HOVERING);
  runUntil(3000); CHECK(!linkDown);
  runUntil(3045); CHECK(linkDown && linkDownSince >= 3000 && linkDownSince <= 3045);
  runUntil(11300); CHECK(state == LINKWD_HOVERING && lands == 0);
  runUntil(11400); CHECK(state == LINKWD_LANDING && lands == 1);
  CHECK(fabsf(lastLandDuration - 5.0f) < 1e-4f);        // z 1.0 / 0.2 m/s
  runUntil(16300); CHECK(stops == 0);
  runUntil(16500); CHECK(stops == 1 && state == LINKWD_LANDING);
  runUntil(20000); CHECK(!flying && state == LINKWD_IDLE && stops == 1);

  // 3 + 4. A hung ground process (link alive, no setpoints): land 9 s into
  // the hover.
  reset();
  runUntil(2000); streaming = false;                    // radio stays up
  runUntil(2340); CHECK(state == LINKWD_HOVERING);
  runUntil(11300); CHECK(state == LINKWD_HOVERING && lands == 0 && !linkDown);
  runUntil(11400); CHECK(state == LINKWD_LANDING && lands == 1);

  // 4 + 6. The ground had handed over to the high-level commander itself (a
  // hold: the app stays idle), then the radio is lost: link down at +1 s,
  // land after > 9 s down.
  reset();
  runUntil(2000); streaming = false; prio = COMMANDER_PRIORITY_HIGHLEVEL; hl = HL_ACTIVE;
  trajEnd = 1000000; radioUp = false;                   // last packet 2000
  runUntil(3045); CHECK(state == LINKWD_IDLE && linkDown);
  runUntil(11990); CHECK(state == LINKWD_IDLE && lands == 0);
  runUntil(12080); CHECK(state == LINKWD_LANDING && lands == 1 && goTos == 0);

  // 4. Link back during a landing: the landing goes on.
  reset();
  runUntil(1000); streaming = false; radioUp = false;
  runUntil(11100); CHECK(state == LINKWD_LANDING);
  radioUp = true;
  runUntil(11500); CHECK(state == LINKWD_LANDING && !linkDown && lands == 1);

  // 4. Duration floor 1.0 s (low z), landVel <= 0 falls back to 0.2 m/s.
  reset(); z = 0.1f;
  runUntil(1000); streaming = false; radioUp = false;
  runUntil(11100); CHECK(state == LINKWD_LANDING && fabsf(lastLandDuration - 1.0f) < 1e-4f);
  reset(); z = 0.5f; landVel = 0.0f;
  runUntil(1000); streaming = false; radioUp = false;
  runUntil(11100); CHECK(state == LINKWD_LANDING && fabsf(lastLandDuration - 2.5f) < 1e-4f);

  // 2. Not flying: idle, no take-over.
  reset(); flying = false;
  runUntil(1000); streaming = false; radioUp = false;
  runUntil(15000); CHECK(state == LINKWD_IDLE && goTos == 0 && lands == 0);

  printf("%s (%d failure%s)\n", failures ? "FAILED" : "OK", failures, failures == 1 ? "" : "s");
  return failures ? 1 : 0;
}
