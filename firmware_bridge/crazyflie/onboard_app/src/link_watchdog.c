/*
 * link_watchdog.c - Crazyflie app-layer "link watchdog" (param/log group
 * `linkwd`).
 *
 * Stock firmware levels out 500 ms after the last streamed setpoint and cuts
 * the motors after 2 s (COMMANDER_WDT_TIMEOUT_STABILIZE / _SHUTDOWN in
 * supervisor.c). With `linkwd.enable` = 1 this app instead hands the vehicle
 * to the high-level commander when the streamed (CRTP) setpoints stop, holds
 * a hover where it is, and lands by itself when the radio link has been down
 * for `linkwd.landMs`.
 *
 * Loop, every 20 ms:
 *   1. enable == 0                       -> state = idle, nothing else.
 *   6. track "link down since" (crtpIsConnected() first seen false; reset
 *      when it is true again).
 *   2. not flying (supervisorIsFlying()) -> state = idle.
 *   3. idle, CRTP priority active, commander inactivity > holdMs
 *        -> high-level relative go_to (0,0,0,0) over 1.0 s, relax the
 *           commander priority, state = hovering.
 *   4. state != landing, and the link down for > landMs, or hovering (rule 3)
 *      for > landMs without the stream coming back (a killed or hung ground
 *      process whose radio link, or cflib's own pings, live on)
 *        -> high-level land to z = 0 over max(z / landVel, 1.0) s, relax the
 *           commander priority if the high-level commander is not in charge,
 *           state = landing.
 *   5. hovering, CRTP priority active and inactivity <= holdMs -> state = idle.
 *   Landing: once the landing trajectory has finished (and the high-level
 *   commander is still in charge) the high-level commander is stopped, which
 *   makes it emit the null setpoint (motors off), as cflib's land() + stop().
 *
 * The project's emulator (sim_hil) implements the same rules in Python.
 */

#include <stdint.h>
#include <stdbool.h>

#include "app.h"

#include "FreeRTOS.h"
#include "task.h"

#include "commander.h"
#include "crtp.h"
#include "crtp_commander_high_level.h"
#include "supervisor.h"
#include "log.h"
#include "param.h"

#define DEBUG_MODULE "LINKWD"
#include "debug.h"

#define LINKWD_PERIOD_MS        20
#define LINKWD_HOVER_DURATION_S 1.0f
#define LINKWD_MIN_LAND_S       1.0f
#define LINKWD_DEFAULT_LAND_VEL 0.2f

enum linkwdState {
  LINKWD_IDLE = 0,
  LINKWD_HOVERING = 1,
  LINKWD_LANDING = 2,
};

enum linkwdCommand {
  LINKWD_CMD_HOVER,
  LINKWD_CMD_LAND,
};

// Parameters
static uint8_t enable = 0;
static uint16_t holdMs = 300;
static uint16_t landMs = 9000;
static float landVel = LINKWD_DEFAULT_LAND_VEL;

// Log
static uint8_t state = LINKWD_IDLE;

// Link tracking (rule 6)
static bool linkDown = false;
static TickType_t linkDownSince = 0;
// When rule 3 took over (rule 4's second trigger)
static TickType_t hoverSince = 0;

// Landing bookkeeping: the high-level commander is stopped once per landing
static bool landStopped = false;
// Console: report a refused high-level command once per episode
static bool refusedReported = false;

static int issueCommand(const enum linkwdCommand cmd, const float landDuration)
{
  if (cmd == LINKWD_CMD_HOVER) {
    // Hover where it is: relative go_to of (0, 0, 0, 0). With a stopped
    // planner this starts from the current state estimate (and velocity).
    return crtpCommanderHighLevelGoTo(0.0f, 0.0f, 0.0f, 0.0f, LINKWD_HOVER_DURATION_S, true);
  }
  return crtpCommanderHighLevelLand(0.0f, landDuration);
}

/*
 * Plan the command first, then hand the commander to the high-level
 * commander the way the firmware's notifySetpointsStop meta-command does
 * (commanderRelaxPriority(), which also tells the high-level commander the
 * current state). Planning first means the high-level commander never gets
 * control while its planner is stopped (a stopped planner emits the null
 * setpoint, i.e. motors off). If a streamed setpoint slipped in between (it
 * stops the planner), the command is planned again.
 */
static bool handToHighLevel(const enum linkwdCommand cmd, const float landDuration)
{
  int result = issueCommand(cmd, landDuration);
  if (result != 0) {
    return false;
  }

  if (commanderGetActivePriority() != COMMANDER_PRIORITY_HIGHLEVEL) {
    commanderRelaxPriority();
    if (crtpCommanderHighLevelIsStopped()) {
      result = issueCommand(cmd, landDuration);
    }
  }

  return result == 0;
}

static void reportRefused(const char* what)
{
  if (!refusedReported) {
    DEBUG_PRINT("%s refused by the high-level commander, retrying\n", what);
    refusedReported = true;
  }
}

void appMain()
{
  const logVarId_t idZ = logGetVarId("stateEstimate", "z");
  TickType_t lastWakeTime = xTaskGetTickCount();

  DEBUG_PRINT("Link watchdog ready (linkwd.enable=%d)\n", enable);

  while (1) {
    vTaskDelayUntil(&lastWakeTime, M2T(LINKWD_PERIOD_MS));
    const TickType_t now = xTaskGetTickCount();

    // 1. Disabled: stock behaviour
    if (enable == 0) {
      state = LINKWD_IDLE;
      linkDown = false;
      refusedReported = false;
      continue;
    }

    // 6. Link down since
    if (crtpIsConnected()) {
      linkDown = false;
    } else if (!linkDown) {
      linkDown = true;
      linkDownSince = now;
    }

    // 2. Not flying
    if (!supervisorIsFlying()) {
      state = LINKWD_IDLE;
      refusedReported = false;
      continue;
    }

    const int priority = commanderGetActivePriority();
    const uint32_t inactivity = commanderGetInactivityTime();
    const bool streamActive = (priority == COMMANDER_PRIORITY_CRTP);
    const bool streamStale = streamActive && (inactivity > M2T(holdMs));

    // 3. Streamed setpoints stopped: hover on the high-level commander
    if (state == LINKWD_IDLE && streamStale) {
      if (handToHighLevel(LINKWD_CMD_HOVER, 0.0f)) {
        state = LINKWD_HOVERING;
        hoverSince = now;
        refusedReported = false;
        DEBUG_PRINT("No setpoint for %lu ms: hovering on the high-level commander\n",
                    (unsigned long)T2M(inactivity));
      } else {
        reportRefused("Hover");
      }
    }

    // 4. Link down, or hovering without a stream, for too long: land
    const bool linkDownTooLong = linkDown && (now - linkDownSince) > M2T(landMs);
    const bool hoveredTooLong = state == LINKWD_HOVERING && (now - hoverSince) > M2T(landMs);
    if (state != LINKWD_LANDING && (linkDownTooLong || hoveredTooLong)) {
      float z = 0.0f;
      if (logVarIdIsValid(idZ)) {
        z = logGetFloat(idZ);
      }
      const float velocity = (landVel > 0.0f) ? landVel : LINKWD_DEFAULT_LAND_VEL;
      float duration = z / velocity;
      if (!(duration > LINKWD_MIN_LAND_S)) {
        duration = LINKWD_MIN_LAND_S;
      }

      if (handToHighLevel(LINKWD_CMD_LAND, duration)) {
        state = LINKWD_LANDING;
        landStopped = false;
        refusedReported = false;
        DEBUG_PRINT("%s for %lu ms: landing from z=%.2f over %.1f s\n",
                    linkDownTooLong ? "Link down" : "No setpoint",
                    (unsigned long)T2M(now - (linkDownTooLong ? linkDownSince : hoverSince)),
                    (double)z, (double)duration);
      } else {
        reportRefused("Land");
      }
    }

    // 5. The stream is back and has taken over again
    if (state == LINKWD_HOVERING && streamActive && !streamStale) {
      state = LINKWD_IDLE;
      DEBUG_PRINT("Setpoint stream back: idle\n");
    }

    // Landing finished: stop the high-level commander (motors off)
    if (state == LINKWD_LANDING && !landStopped &&
        commanderGetActivePriority() == COMMANDER_PRIORITY_HIGHLEVEL &&
        crtpCommanderHighLevelIsTrajectoryFinished()) {
      crtpCommanderHighLevelStop();
      landStopped = true;
      DEBUG_PRINT("Landed: high-level commander stopped\n");
    }
  }
}

/**
 * Link watchdog: hover on the high-level commander when the streamed setpoints
 * stop, land when the radio link stays down.
 */
PARAM_GROUP_START(linkwd)
/**
 * @brief Nonzero to enable the link watchdog (default: 0, stock behaviour)
 */
PARAM_ADD(PARAM_UINT8, enable, &enable)
/**
 * @brief Streamed-setpoint silence (ms) after which the app takes over (default: 300)
 */
PARAM_ADD(PARAM_UINT16, holdMs, &holdMs)
/**
 * @brief Time (ms) the radio link must be down before the app lands (default: 9000)
 */
PARAM_ADD(PARAM_UINT16, landMs, &landMs)
/**
 * @brief Landing speed (m/s): duration = max(z / landVel, 1.0) s (default: 0.2)
 */
PARAM_ADD(PARAM_FLOAT, landVel, &landVel)
PARAM_GROUP_STOP(linkwd)

/**
 * Link watchdog state.
 */
LOG_GROUP_START(linkwd)
/**
 * @brief 0 idle, 1 hovering (took over from a lost stream), 2 landing
 */
LOG_ADD(LOG_UINT8, state, &state)
LOG_GROUP_STOP(linkwd)
